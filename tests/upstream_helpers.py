"""Helpers shared by the upstream backbone tests (a uniquely named module; tests/ is on sys.path)."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any


def wrap(backbone: Any, module: str, **kwargs: Any) -> Any:
    """``BackboneWrapper`` with the upstream module's ``HOOKS`` and its adapter (``<Name>Adapter``)."""
    from tracs_plugins.lightning import BackboneWrapper

    mod = importlib.import_module(f"backbones.{module}")
    adapter = next(getattr(mod, n) for n in mod.__all__ if n.endswith("Adapter") and n != "BackboneAdapter")
    return BackboneWrapper(backbone, hooks=mod.HOOKS, adapter=adapter(), **kwargs)


def first_batch(root: Path, n: int, split: str = "test") -> dict[str, Any]:
    """The first batch of ``n`` scenarios of ``split``, as ``AV2DataModule`` serves it."""
    from tracs_plugins.lightning.datamodule import AV2DataModule

    dm = AV2DataModule(root, batch_size=n, **{f"{split}_subset": n})
    dm.setup("test" if split == "test" else "validate")
    return next(iter(dm.test_dataloader() if split == "test" else dm.val_dataloader()))


def run_python(*parts: str, extra_path: Path | None = None) -> str:
    """Run the (each dedented) code ``parts`` in a fresh interpreter with the repository importable.

    A clean ``sys.modules``: the CPU kernel stand-ins register themselves under upstream names.
    """
    import os
    import subprocess
    import sys
    import textwrap

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    paths = [str(repo)] + ([str(extra_path)] if extra_path else [])
    env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    code = "\n".join(textwrap.dedent(part) for part in parts)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=repo,
                          timeout=300)
    assert proc.returncode == 0, f"subprocess failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


#: the three ways a scenario can reach a backbone: as recorded, without the other agents' future
#: rows (agents leaving the view), and without any future row (an AV2 test-split folder)
FUTURE_VARIANTS = ("recorded", "others_future_removed", "all_future_removed")
#: the split each variant is read as: the future exists in val (agents may leave the view), not in test
VARIANT_SPLIT = {"recorded": "val", "others_future_removed": "val", "all_future_removed": "test"}


def future_variants(scenario_dirs: list[Path], out: Path, num_history_steps: int = 50) -> dict[str, Path]:
    """One data root per :data:`FUTURE_VARIANTS` holding ``scenario_dirs`` (maps symlinked, parquets filtered).

    A variant lies in the split of :data:`VARIANT_SPLIT`: the scenario as recorded and without the
    other agents' future are val scenarios, the one without any future a test-split one, so the
    caches must also agree whatever the split is called.
    """
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    roots = {}
    for variant in FUTURE_VARIANTS:
        root = out / variant
        for folder in scenario_dirs:
            target = root / VARIANT_SPLIT[variant] / folder.name
            target.mkdir(parents=True)
            for f in folder.iterdir():
                if f.suffix == ".json":
                    (target / f.name).symlink_to(f.resolve())
            table = pq.read_table(folder / f"scenario_{folder.name}.parquet")
            past = pc.less(table.column("timestep"), num_history_steps)
            if variant == "others_future_removed":
                focal = pc.equal(table.column("object_category"), 3)
                table = table.filter(pc.or_(past, focal))
            elif variant == "all_future_removed":
                table = table.filter(past)
            pq.write_table(table, target / f"scenario_{folder.name}.parquet")
        roots[variant] = root
    return roots


def predict_cache_arrays(config: Path, root: Path, cache_dir: Path, split: str = "test") -> dict[str, Any]:
    """`tracs predict` with ``config`` on ``root``'s ``split`` into ``cache_dir``; the cache's forecast arrays."""
    import numpy as np
    import yaml

    from tracs_plugins.cache import load_cache
    from tracs_plugins.lightning.cli import main

    cache_dir.parent.mkdir(parents=True, exist_ok=True)
    overlay = cache_dir.parent / f"{cache_dir.name}.yaml"
    overlay.write_text(yaml.safe_dump({
        "trainer": {"callbacks": [{"class_path": "tracs_plugins.lightning.PredictionCacheWriter",
                                   "init_args": {"cache_dir": str(cache_dir)}}]},
        "data": {"root": str(root), "predict_split": split}}))
    assert main(["predict", "--config", str(config), "--config", str(overlay)]) == 0
    cached = load_cache(cache_dir)
    f = cached.forecast
    arrays = {name: np.asarray(getattr(f, name).double()) for name in
              ("trajectories", "probabilities", "focal_embedding", "scene_embedding")}
    if f.other_agents is not None:
        arrays.update(other_positions=np.asarray(f.other_agents.positions.double()),
                      other_valid=np.asarray(f.other_agents.valid), other_classes=np.asarray(f.other_agents.agent_class))
    arrays["ids"] = np.array([f"{s}/{t}" for s, t in zip(f.scenario_id, f.track_id, strict=True)])
    return arrays


def assert_future_blind(config: Path, scenario_dirs: list[Path], tmp_path: Path, atol: float = 1e-6) -> None:
    """The prediction caches of the three :data:`FUTURE_VARIANTS` of ``scenario_dirs`` hold the same arrays."""
    import numpy as np

    roots = future_variants(scenario_dirs, tmp_path / "variants")
    caches = {v: predict_cache_arrays(config, r, tmp_path / "caches" / v, VARIANT_SPLIT[v]) for v, r in roots.items()}
    recorded = caches["recorded"]
    assert recorded.get("other_valid") is None or recorded["other_valid"].any(), "no other agent to compare"
    for variant in FUTURE_VARIANTS[1:]:
        assert set(caches[variant]) == set(recorded), variant
        for name, value in recorded.items():
            other = caches[variant][name]
            assert other.shape == value.shape, (variant, name, other.shape, value.shape)
            if value.dtype.kind in "fc":
                np.testing.assert_allclose(other, value, rtol=0, atol=atol, err_msg=f"{variant}: {name}")
            else:
                assert np.array_equal(other, value), (variant, name)
