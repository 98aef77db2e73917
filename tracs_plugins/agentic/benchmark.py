"""Many runs: every regulation x every coder model x every seed, resumable.

Each run writes ``OUT/<model>/<regulation>.seed<k>.trace.json`` (atomically, after every
iteration) and, when accepted, ``<regulation>.seed<k>.resin`` beside it. A re-run skips
every run whose trace says ``status: finished`` (writing its ``.resin`` from the trace if a
kill came between the two); killed or broken-off runs start afresh.
No failure of one run stops the batch.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from tracs_plugins.files import atomic_write_text

from .client import ChatClient, ClientSettings
from .loop import write_rules
from .trace import TraceError, load_trace

__all__ = ["BenchmarkSummary", "regulation_files", "run_benchmark", "slug"]

log = logging.getLogger(__name__)


@dataclass
class BenchmarkSummary:
    """What a benchmark call did: runs done now, skipped as finished before, accepted, broken off."""

    done: int = 0
    skipped: int = 0
    accepted: int = 0
    failed: int = 0  # broke off (endpoint unreachable) or raised: re-run to retry them


def slug(name: str) -> str:
    """A file-name-safe form of a model name (``Qwen/Qwen3-27B`` -> ``Qwen_Qwen3-27B``)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "model"


def regulation_files(folder: str | Path) -> list[Path]:
    """The ``*.txt`` regulations of ``folder``, sorted; the error says what was expected."""
    folder = Path(folder)
    files = sorted(folder.glob("*.txt")) if folder.is_dir() else []
    if not files:
        raise FileNotFoundError(
            f"{folder}: no regulations found (expected a folder of plain-text *.txt files, "
            "e.g. configs/regulations)"
        )
    return files


def _finished(path: Path) -> bool:
    try:
        return path.is_file() and load_trace(path).get("status") == "finished"
    except TraceError:
        return False


def _restore_program(trace_path: Path, program_path: Path) -> None:
    """A run killed between its finished trace and its ``.resin``: the trace holds the program."""
    if program_path.exists():
        return
    trace = load_trace(trace_path)
    if trace.get("accepted") and trace.get("final_program"):
        atomic_write_text(program_path, trace["final_program"])
        log.info("%s: restored from its finished trace", program_path)


def run_benchmark(
    regulations: str | Path,
    models: Sequence[str],
    seeds: Sequence[int],
    out: str | Path,
    coder: ClientSettings,
    judge: ClientSettings,
    judge_model: str | None = None,
    max_iterations: int = 10,
    history_cycles: int = 3,
    probe_samples: int = 4096,
    on_run: Callable[[Path, str], None] | None = None,
) -> BenchmarkSummary:
    """Run every regulation x model x seed not finished yet.

    ``coder`` and ``judge`` are templates: the model and seed are set per run; the judge is
    ``judge_model`` if given, else the run's coder model (each model judges itself).
    """
    summary = BenchmarkSummary()
    for model in models:
        for reg in regulation_files(regulations):
            text = reg.read_text(encoding="utf-8")
            for seed in seeds:
                trace_path = Path(out) / slug(model) / f"{reg.stem}.seed{seed}.trace.json"
                program_path = trace_path.with_name(trace_path.name.removesuffix(".trace.json") + ".resin")
                if _finished(trace_path):
                    summary.skipped += 1
                    _restore_program(trace_path, program_path)
                    continue
                c = ChatClient(replace(coder, model=model, seed=seed))
                j = ChatClient(replace(judge, model=judge_model or model, seed=seed))
                try:
                    run = write_rules(
                        text,
                        c,
                        j,
                        max_iterations,
                        name=reg.stem,
                        trace_path=trace_path,
                        history_cycles=history_cycles,
                        probe_samples=probe_samples,
                        seed=seed,
                    )
                except (
                    Exception
                ) as exc:  # a bug or a bad answer must not stop the batch; the trace stays unfinished
                    log.error("%s: run failed: %s", trace_path, exc)
                    summary.failed += 1
                    continue
                summary.done += 1
                if run.error:
                    summary.failed += 1
                    log.warning("%s: %s", trace_path, run.error)
                if run.accepted and run.program is not None:
                    summary.accepted += 1
                    atomic_write_text(program_path, run.program)
                if on_run is not None:
                    on_run(trace_path, "accepted" if run.accepted else run.trace["status"])
    return summary
