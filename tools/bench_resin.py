"""Benchmark: the conjunction of the paper's seven rules over random points with mixed agent classes.

Prints points/s of ``CompiledProgram.evaluate`` (NumPy in, NumPy out) on 1,000,000 points
(best of ``--repeats``), and, where ``pyresin`` 0.2.0 is installed, its batched evaluation
of the same program (rewritten to its dialect: no ``<=``/``>=``, context atoms declared
as sources) measured in the same run. pyresin needs ~0.3 ms per point here, so it runs
on a ``--pyresin-points`` subset of the same data; the ratio compares throughputs.
The last line is the ratio (or points/s without pyresin).

    .venv/bin/python tools/bench_resin.py [--points 1000000] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path

import numpy as np
import torch  # noqa: F401  (imported as in the TraCS pipeline: the evaluator then uses torch's vectorised erfc)

from tracs_plugins.resin import load_rules
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import AGENT_CLASSES, CONTEXT_ATOMS, SourceKind, lookup

RULES = Path(__file__).resolve().parents[1] / "configs" / "rules" / "all.resin"


def random_sources(atoms: dict[str, SourceKind], n: int, seed: int) -> dict:
    """Uniformly mixed agent classes; distances 0-20 m with std 0.1-2 m; speeds -10..60."""
    rng = np.random.default_rng(seed)
    classes = rng.integers(0, len(AGENT_CLASSES), n)
    out: dict = {}
    for key, kind in atoms.items():
        if key in CONTEXT_ATOMS:
            out[key] = (classes == AGENT_CLASSES.index(CONTEXT_ATOMS[key])).astype(np.float64)
        elif kind is SourceKind.DENSITY:
            out[key] = Normal(rng.uniform(0.0, 20.0, n), rng.uniform(0.1, 2.0, n))
        elif kind is SourceKind.NUMBER:
            out[key] = rng.uniform(-10.0, 60.0, n)
        else:
            out[key] = rng.random(n)
    return out


def to_pyresin_dialect(text: str) -> str:
    """pyresin 0.2.0 has no <= / >=, and treats undeclared atoms as false: rewrite ``a <= t`` as
    ``not a_gt_t`` with ``a_gt_t if a > t`` (``>=`` likewise) and declare the context atoms."""
    helpers: list[str] = []

    def rewrite(m: re.Match) -> str:
        atom, op, value = m.group(1), m.group(2), m.group(3)
        strict = ">" if op == "<=" else "<"
        name = re.sub(r"\W+", "_", atom).strip("_") + ("_gt_" if op == "<=" else "_lt_") + value.replace(".", "p")
        helpers.append(f"{name} if {atom} {strict} {value}.")
        return f"not {name}"

    body = re.sub(r"([a-z_]+(?:\([a-z_]+\))?)\s*(<=|>=)\s*([0-9]+(?:\.[0-9]+)?)", rewrite, text)
    context = [f'{key} <- source("/context/{key}", Probability).' for key in CONTEXT_ATOMS]
    return "\n".join(context + list(dict.fromkeys(helpers))) + "\n" + body


def bench_ours(program, sources: dict, n: int, repeats: int, threads: int | None,
               validate: bool) -> tuple[float, float]:
    """(points per wall-clock second, points per CPU-second summed over threads), best of ``repeats``."""
    program.evaluate(sources, threads=threads, validate=validate)  # warm-up (builds the plans)
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        program.evaluate(sources, threads=threads, validate=validate)
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return n / wall, n / cpu


def bench_pyresin(text: str, sources: dict, m: int, reference: np.ndarray) -> tuple[float, float, float] | None:
    """(points per wall-clock second, points per CPU-second, max |difference| to ours) on ``m`` points."""
    try:
        from resin import Resin
    except ImportError:
        return None
    sub = {k: Normal(v.mean[:m], v.std[:m]) if isinstance(v, Normal) else v[:m] for k, v in sources.items()}
    sub |= {k: np.zeros(m) for k in CONTEXT_ATOMS if k not in sub}
    sub.setdefault("approaches(vehicle)", np.full(m, 0.5))  # declared by the rules, simplified away by ours
    engine = Resin.compile(to_pyresin_dialect(text), value_size=m)
    circuit = engine.get_reactive_circuit()
    writers = {k: engine.make_writer(lookup(k).topic) for k in sub}
    t0, c0 = time.perf_counter(), time.process_time()
    for key, value in sub.items():
        if isinstance(value, Normal):
            writers[key].write("normal", [value.mean, value.std])
        else:
            writers[key].write(value)
    t_write, c_write = time.perf_counter() - t0, time.process_time() - c0
    time.sleep(0.5)  # writers deliver asynchronously; delivery latency is not counted
    t0, c0 = time.perf_counter(), time.process_time()
    result = circuit.full_update()["/landscape"]
    elapsed, cpu = t_write + time.perf_counter() - t0, c_write + time.process_time() - c0
    return m / elapsed, m / cpu, float(np.max(np.abs(result - reference[:m])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="NumPy worker threads (default: all cores)")
    parser.add_argument("--pyresin-points", type=int, default=5_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    program = load_rules(RULES)
    sources = random_sources(program.required_atoms, args.points, args.seed)
    print(f"program: {RULES.name}, {len(program.required_atoms)} source atoms, "
          f"{args.points:,} points, 5 agent classes mixed uniformly")
    cores = len(os.sched_getaffinity(0))
    raw, raw_cpu = bench_ours(program, sources, args.points, args.repeats, args.threads, validate=False)
    ours, ours_cpu = bench_ours(program, sources, args.points, args.repeats, args.threads, validate=True)
    print(f"tracs resin, numpy, validate=False: {raw / 1e6:.2f} M points/s "
          f"({raw_cpu / 1e6:.2f} M points per CPU-second)")
    print(f"tracs resin, numpy, validate=True (default): {ours / 1e6:.2f} M points/s "
          f"({ours_cpu / 1e6:.2f} M points per CPU-second)")
    load = os.getloadavg()[0]
    if load > cores:
        print(f"note: load average {load:.1f} on {cores} cores, wall-clock figures are depressed; "
              f"{cores} idle cores would give about {cores * ours_cpu / 1e6:.1f} M points/s (CPU-time x cores)")
    reference = program.evaluate(sources)
    measured = bench_pyresin(RULES.read_text(), sources, min(args.pyresin_points, args.points), reference)
    if measured is None:
        print("pyresin not installed: no ratio")
        print(f"{ours:.0f} points/s")
        return
    theirs, theirs_cpu, diff = measured
    print(f"pyresin 0.2.0 batched (value_size={min(args.pyresin_points, args.points):,}): {theirs:,.0f} points/s "
          f"({theirs_cpu:,.0f} points per CPU-second); max |difference| to ours {diff:.1e}")
    print(f"speed-up per CPU-second: {ours_cpu / theirs_cpu:,.0f}x")
    print(f"speed-up vs pyresin 0.2.0: {ours / theirs:,.0f}x")


if __name__ == "__main__":
    main()
