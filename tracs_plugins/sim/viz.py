"""Render generated scenarios with av2's own scenario visualisation (MP4) or one frame of it (PNG)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["render_video", "render_frame"]


def render_video(scenario_dir: str | Path, out_mp4: str | Path) -> Path:
    """av2's ``visualize_scenario`` on a scenario folder: an MP4 of all timesteps."""
    import matplotlib
    from av2.datasets.motion_forecasting.viz.scenario_visualization import visualize_scenario

    from tracs_plugins.scene import load_scene

    matplotlib.use("Agg")
    scene = load_scene(scenario_dir)
    out = Path(out_mp4)
    out.parent.mkdir(parents=True, exist_ok=True)
    visualize_scenario(scene.scenario, scene.static_map, out)
    return out.with_suffix(".mp4")


_TINTS = {"BUS": ("#C0392B", "bus lane"), "BIKE": ("#27AE60", "bike lane")}


def _annotate(ax, scene) -> None:
    """Tint bus/bike lanes and crossings, and draw solid marks bold, over av2's grey map."""
    import numpy as np
    from matplotlib.patches import Patch

    m = scene.static_map
    for ls in m.vector_lane_segments.values():
        tint = _TINTS.get(ls.lane_type.value)
        if tint:
            poly = ls.polygon_boundary[:, :2]
            ax.fill(poly[:, 0], poly[:, 1], color=tint[0], alpha=0.35, lw=0)
        for bound, mark in ((ls.left_lane_boundary, ls.left_mark_type), (ls.right_lane_boundary, ls.right_mark_type)):
            if "SOLID" in mark.value and not ls.is_intersection:
                color = "#F4D03F" if "YELLOW" in mark.value else "white"
                ax.plot(bound.xyz[:, 0], bound.xyz[:, 1], color=color, lw=1.2)
    for xing in m.vector_pedestrian_crossings.values():
        poly = np.concatenate([xing.edge1.xyz[:, :2], xing.edge2.xyz[::-1, :2]])
        ax.fill(poly[:, 0], poly[:, 1], color="#F1C40F", alpha=0.55, lw=0)
    handles = [Patch(color=c, alpha=0.5, label=t) for c, t in _TINTS.values()]
    handles.append(Patch(color="#F1C40F", alpha=0.6, label="pedestrian crossing"))
    ax.legend(handles=handles, loc="lower right", fontsize=6, framealpha=0.8)


def render_frame(
    scenario_dir: str | Path, out_png: str | Path, timestep: int | None = None, dpi: int = 110, annotate: bool = False
) -> Path:
    """One frame of av2's visualisation (its own map and track plotting helpers) saved as PNG.

    ``timestep`` defaults to the last step, so the focal agent's whole path is drawn;
    pedestrian crossings are shown (av2 hides them by default). ``annotate`` tints bus
    and bike lanes and crossings and draws solid marks bold (for the docs).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from av2.datasets.motion_forecasting.viz import scenario_visualization as av2viz

    from tracs_plugins.scene import load_scene

    scene = load_scene(scenario_dir)
    t = scene.num_steps - 1 if timestep is None else int(timestep)
    fig, ax = plt.subplots(figsize=(6, 6))
    av2viz._plot_static_map_elements(scene.static_map, show_ped_xings=True)
    if annotate:
        _annotate(ax, scene)
    bounds = av2viz._plot_actor_tracks(ax, scene.scenario, t)
    if bounds:
        pad = av2viz._PLOT_BOUNDS_BUFFER_M
        ax.set_xlim(bounds[0] - pad, bounds[1] + pad)
        ax.set_ylim(bounds[2] - pad, bounds[3] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(f"{scene.scenario_id}: focal {scene.focal_class} ({scene.scenario.focal_track_id}), t={t}",
                 fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return out
