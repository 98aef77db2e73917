"""Pictures of a scene's features with a value field (relation probability, P(landscape)) on top."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_write_bytes

from .config import StarMapConfig
from .features import SceneFeatures
from .grid import Grid

__all__ = ["draw_map", "save_field"]

_AREA_STYLE = {
    "drivable_area": dict(facecolor="#eeeeee", edgecolor="#bbbbbb", lw=0.6, zorder=0),
    "vehicle_lane": dict(facecolor="none", edgecolor="#9e9e9e", lw=0.4, zorder=1),
    "bus_lane": dict(facecolor="none", edgecolor="#d32f2f", lw=0.8, zorder=1),
    "bike_lane": dict(facecolor="none", edgecolor="#2e7d32", lw=0.8, zorder=1),
    "intersection": dict(facecolor="none", edgecolor="#6a1b9a", lw=0.6, ls=":", zorder=1),
    "crossing": dict(facecolor="none", edgecolor="#0d47a1", lw=0.8, hatch="///", zorder=1),
}
_LINE_STYLE = {
    "solid_line": dict(color="#424242", lw=0.9, ls="-", zorder=2),
    "dashed_line": dict(color="#424242", lw=0.7, ls="--", zorder=2),
    "focal_lane": dict(color="#ff6f00", lw=1.2, ls="-", zorder=3),
}
_AGENT_COLOR = {
    "vehicle": "#1565c0",
    "bus": "#c62828",
    "cyclist": "#2e7d32",
    "motorcyclist": "#6a1b9a",
    "pedestrian": "#ef6c00",
}


def draw_map(ax: Any, features: SceneFeatures, config: StarMapConfig, step: int = 0) -> None:
    """Draw the feature types, the focal history, and other agents at future ``step``."""
    import shapely
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for name, style in _AREA_STYLE.items():
        mf = features.map_features[name]
        if not mf.present:
            continue
        for poly in shapely.get_parts(mf.geometry):
            rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
            verts = np.concatenate(rings)
            codes = np.concatenate(
                [[MplPath.MOVETO] + [MplPath.LINETO] * (len(r) - 2) + [MplPath.CLOSEPOLY] for r in rings]
            )
            ax.add_patch(PathPatch(MplPath(verts, codes), **style))
    for name, style in _LINE_STYLE.items():
        for comp in features.map_features[name].components:
            xy = np.asarray(comp.coords)
            ax.plot(xy[:, 0], xy[:, 1], **style)
    hist = features.history
    ax.plot(hist[:, 0], hist[:, 1], color="black", lw=1.5, zorder=5, label="focal history")
    for cls, color in _AGENT_COLOR.items():
        agents = features.agents.at_steps(cls, step + 1, config)
        if agents.count:
            p = agents.positions[:, step][agents.valid[:, step]]
            ax.scatter(p[:, 0], p[:, 1], s=14, color=color, edgecolor="white", lw=0.4, zorder=6, label=cls)


def save_field(
    features: SceneFeatures,
    config: StarMapConfig,
    grid: Grid,
    image: np.ndarray,
    out: str | Path,
    title: str,
    label: str,
    vmin: float = 0.0,
    vmax: float = 1.0,
    cmap: str = "viridis",
) -> Path:
    """Map + value field as a PNG, written atomically; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=130)
    draw_map(ax, features, config)
    extent = (grid.xs[0], grid.xs[-1], grid.ys[0], grid.ys[-1])
    im = ax.imshow(
        image,
        origin="lower",
        extent=extent,
        vmin=vmin,
        vmax=vmax,
        cmap=cmap,
        alpha=0.65,
        zorder=0.5,
        interpolation="nearest",
    )
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=label)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, city frame)")
    ax.set_ylabel("y (m, city frame)")
    ax.set_title(title, fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper right", fontsize=7, framealpha=0.8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    out = Path(out)
    atomic_write_bytes(out, buf.getvalue())
    return out
