"""``generate_dataset``: plan episodes per split, run them (in parallel), write the manifest.

Determinism: each episode's network, demand and SUMO seed derive only from
``(config.seed, episode index)``, so the files do not depend on the number of workers
or on interruptions. Resumability: every finished episode leaves a record under
``<root>/.sim/episodes/``; a rerun with the same config skips those episodes and,
inside an unfinished one, every scenario folder already complete.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import multiprocessing as mp
import os
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from tracs_plugins.files import atomic_write_text
from tracs_plugins.sim.binaries import find_binary
from tracs_plugins.sim.checks import check_config, check_network
from tracs_plugins.sim.config import SimConfig
from tracs_plugins.sim.episode import EpisodeSpec, run_episode
from tracs_plugins.sim.errors import DemandError, SimError
from tracs_plugins.sim.netmodel import read_network
from tracs_plugins.sim.scenario import is_complete

__all__ = ["generate_dataset", "plan_episodes", "config_hash", "data_digest", "MANIFEST_NAME"]

logger = logging.getLogger(__name__)

MANIFEST_NAME = "manifest.json"
_STATE_DIR = ".sim"
#: Extra episodes allowed (as a multiple of the planned ones) to make up shortfalls.
_MAX_EXTRA_FACTOR = 1.0


def config_hash(cfg: SimConfig) -> str:
    """Hash of everything that changes the output (not ``root``, ``workers`` or ``writer``)."""
    data = cfg.to_dict()
    data.pop("root", None)
    data.pop("workers", None)
    data.pop("writer", None)  # both writers produce the same table
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _split_targets(cfg: SimConfig) -> dict[str, int]:
    names = list(cfg.splits)
    raw = {s: cfg.num_scenarios * cfg.splits[s] for s in names}
    out = {s: int(math.floor(v)) for s, v in raw.items()}
    for s in sorted(names, key=lambda s: -(raw[s] - out[s]))[: cfg.num_scenarios - sum(out.values())]:
        out[s] += 1
    return out


def _episode_seed(master: int, index: int) -> int:
    return int(np.random.SeedSequence([master, index, 0]).generate_state(1)[0] % (2**31 - 1))


def plan_episodes(cfg: SimConfig, start_index: int = 0, targets: dict[str, int] | None = None) -> list[EpisodeSpec]:
    """Episodes covering ``targets`` scenarios per split (default: the config's split shares)."""
    targets = _split_targets(cfg) if targets is None else targets
    specs: list[EpisodeSpec] = []
    index = start_index
    for split, total in targets.items():
        left = total
        while left > 0:
            q = min(cfg.scenarios_per_episode, left)
            kind = cfg.network.kinds[index % len(cfg.network.kinds)]
            specs.append(EpisodeSpec(index, split, q, kind, _episode_seed(cfg.seed, index)))
            left -= q
            index += 1
    return specs


def _record_path(root: Path, index: int) -> Path:
    return root / _STATE_DIR / "episodes" / f"episode_{index:05d}.json"


def _worker(args: tuple[SimConfig, EpisodeSpec]) -> dict[str, Any]:
    cfg, spec = args
    record = run_episode(cfg, spec, work_parent=Path(cfg.root) / _STATE_DIR / "tmp")
    atomic_write_text(_record_path(Path(cfg.root), spec.index), json.dumps(record))
    return record


def _check_resume(root: Path, digest: str) -> None:
    stamp = root / _STATE_DIR / "config_hash"
    if stamp.is_file():
        old = stamp.read_text().strip()
        if old != digest:
            raise SimError(
                f"{root} holds scenarios generated with another config (hash {old}, now {digest}); "
                "write to a new --out folder or delete the old one"
            )
    else:
        atomic_write_text(stamp, digest + "\n")


def _run(cfg: SimConfig, specs: list[EpisodeSpec], records: dict[int, dict[str, Any]], progress: bool) -> None:
    todo = []
    for spec in specs:
        path = _record_path(Path(cfg.root), spec.index)
        record = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
        if record is not None and all(
            is_complete(Path(cfg.root) / s["split"] / sid, sid) for sid, s in record["scenarios"].items()
        ):
            records[spec.index] = record
        else:  # never run, or folders deleted since: rerun (complete folders are skipped inside)
            todo.append(spec)
    if not todo:
        return
    workers = cfg.workers or (os.cpu_count() or 1)
    workers = max(1, min(workers, len(todo)))
    bar = None
    if progress:  # alive from the first second: a spinner and the elapsed time while episodes run
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("episodes"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                       transient=False)
        bar.start()
        bar.console.print(f"SUMO: {len(todo)} episodes of up to {cfg.scenarios_per_episode} scenarios each, "
                          f"{workers} process{'es' if workers > 1 else ''}")
        task = bar.add_task("simulating", total=len(todo))

    def done(rec: dict[str, Any]) -> None:
        records[rec["index"]] = rec
        if bar is not None:
            written = sum(len(r["scenarios"]) for r in records.values())
            bar.update(task, advance=1, description=f"simulating ({written:,} scenarios written)")

    try:
        if workers == 1:
            for rec in map(_worker, [(cfg, s) for s in todo]):
                done(rec)
        else:
            # fork where the platform has it (as torch's DataLoader does): no re-import of the
            # caller's __main__, so scripts without a main guard work; spawn elsewhere
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            with mp.get_context(method).Pool(workers) as pool:
                for rec in pool.imap_unordered(_worker, [(cfg, s) for s in todo]):
                    done(rec)
    finally:
        if bar is not None:
            bar.stop()


def _sumo_version() -> str:
    try:
        from importlib.metadata import version

        return version("eclipse-sumo")
    except Exception:  # noqa: BLE001 - the version is informative only
        return "unknown"


def generate_dataset(config: SimConfig, progress: bool = True) -> Path:
    """Generate ``config.num_scenarios`` AV2-format scenarios under ``config.root``; return the root.

    Raises:
        SumoNotFoundError: a SUMO binary is missing.
        NetworkError / DemandError / SimConfigError: the config cannot work (the message names the field).
    """
    for tool in ("sumo", "netgenerate", "netconvert"):
        find_binary(tool)
    check_config(config)
    if config.network.net_file is not None:  # a user network: fail before any worker starts
        check_network(read_network(config.network.net_file), config)
    root = Path(config.root)
    root.mkdir(parents=True, exist_ok=True)
    digest = config_hash(config)
    _check_resume(root, digest)
    (root / _STATE_DIR / "tmp").mkdir(parents=True, exist_ok=True)
    targets = _split_targets(config)
    specs = plan_episodes(config, 0, targets)
    records: dict[int, dict[str, Any]] = {}
    _run(config, specs, records, progress)
    planned = len(specs)
    next_index = planned
    while True:
        have = Counter(s["split"] for r in records.values() for s in r["scenarios"].values())
        short = {s: n - have.get(s, 0) for s, n in targets.items() if n - have.get(s, 0) > 0}
        if not short:
            break
        if next_index - planned >= max(1, int(_MAX_EXTRA_FACTOR * planned)):
            raise DemandError(
                f"only {dict(have)} of {targets} scenarios could be cut after {next_index} episodes: too few agents "
                "are fully observed for a whole window; raise demand.agents_per_minute or demand.duration_s, lower "
                "window.min_focal_path_m, or widen window.focal_mix"
            )
        extra = plan_episodes(config, next_index, short)
        next_index += len(extra)
        _run(config, extra, records, progress)
    manifest = _manifest(config, digest, records, targets)
    manifest["data_digest"] = data_digest(root, {sid: s["split"] for sid, s in manifest["scenarios"].items()})
    atomic_write_text(root / MANIFEST_NAME, json.dumps(manifest, indent=1, sort_keys=False))
    logger.info("wrote %d scenarios under %s", manifest["num_scenarios"], root)
    return root


def data_digest(root: str | Path, splits: dict[str, str]) -> str:
    """sha256 over every file of the scenarios ``{scenario id: split}`` (names and bytes, in sorted order).

    The generator is deterministic, so two data sets agree exactly when their digests do: on
    another machine too, which tells a changed data set from a backbone that trained differently.
    """
    total = hashlib.sha256()
    for sid, split in sorted(splits.items(), key=lambda item: (item[1], item[0])):
        folder = Path(root) / split / sid
        for file in sorted(p for p in folder.iterdir() if p.is_file()):
            total.update(f"{split}/{sid}/{file.name}\0".encode())
            total.update(hashlib.sha256(file.read_bytes()).digest())
    return total.hexdigest()


def _manifest(cfg: SimConfig, digest: str, records: dict[int, dict[str, Any]], targets: dict[str, int]) -> dict[str, Any]:
    scenarios: dict[str, dict[str, Any]] = {}
    taken: Counter[str] = Counter()
    for index in sorted(records):
        for sid, s in records[index]["scenarios"].items():
            if taken[s["split"]] < targets[s["split"]]:
                scenarios[sid] = s
                taken[s["split"]] += 1
    focal = defaultdict(Counter)
    tracks: Counter[str] = Counter()
    injected_focal: Counter[str] = Counter()
    observed_focal: Counter[str] = Counter()
    injected_tracks: Counter[str] = Counter()
    for s in scenarios.values():
        focal[s["split"]][s["focal_class"]] += 1
        tracks.update(s["tracks_by_type"])
        if s["focal_violation"]:
            injected_focal[s["focal_violation"]] += 1
        observed_focal.update(s["focal_observed"])
        injected_tracks.update(s["injected"].values())
    rates: dict[str, dict[str, Any]] = {}
    for name in cfg.violations.__dataclass_fields__:
        if name == "speeding_factor":
            continue
        total: Counter[str] = Counter()
        for r in records.values():
            total.update(r["violations"][name])
        entry: dict[str, Any] = {"configured": cfg.violations.rate(name), **total}
        if total["applicable"]:
            entry["injected_rate"] = total["injected"] / total["applicable"]
        if "injected_observed" in total and total["injected"]:
            entry["observed_given_injected"] = total["injected_observed"] / total["injected"]
            compliant = total["applicable"] - total["injected"]
            entry["observed_given_compliant"] = total["compliant_observed"] / max(compliant, 1)
        rates[name] = entry
    return {
        "format": "tracs-sim/1 (AV2 motion-forecasting layout)",
        "generator": "tracs_plugins.sim",
        "sumo_version": _sumo_version(),
        "seed": cfg.seed,
        "config_hash": digest,
        "config": cfg.to_dict(),
        "num_scenarios": len(scenarios),
        "splits": {s: int(taken[s]) for s in targets},
        "focal_class_counts": {s: dict(focal[s]) for s in targets},
        "track_counts_by_type": dict(tracks),
        "violations": {
            "focal_injected": dict(injected_focal),
            "focal_observed": dict(observed_focal),
            "tracks_injected": dict(injected_tracks),
            "agent_rates": rates,
        },
        "episodes": [
            {k: records[i][k] for k in ("index", "split", "kind", "seed", "quota", "agents_simulated", "agents_by_class")}
            | {"written": sum(1 for s in records[i]["scenarios"] if s in scenarios)}
            for i in sorted(records)
        ],
        "scenarios": scenarios,
    }
