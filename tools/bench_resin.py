"""Benchmark: the conjunction of the paper's seven rules over random points with mixed agent classes.

Measures ``CompiledProgram.evaluate`` (NumPy in, NumPy out) on ``--points`` points
(default 1,000,000, the five agent classes mixed uniformly) and, where ``pyresin`` 0.2.0 is
installed, pyresin's batched evaluation of the same rules on the SAME points, in the same run:

- pyresin as its user would run TraCS: the agent class is fixed per scene, so there is one
  program per class with the class as a fact (``is_bus.`` for the bus program; the other
  class atoms are undeclared, which pyresin treats as false, exactly what ours computes for
  that class). The points are partitioned by class (untimed, like any input preparation)
  and each class's points go through its program at once (``value_size`` = that class's
  point count). The rules are rewritten to pyresin's dialect (no ``<=``/``>=``, see
  :func:`to_pyresin_dialect`); ``approaches(vehicle)``, declared by the rules but simplified
  away by ours, is written as 0.5.
- protocol, both sides alike: compilation excluded (ours: ``load_rules``; pyresin:
  ``Resin.compile``), one untimed warm-up pass each, then ``--repeats`` timed passes each,
  best taken, the two sides' repeats interleaved so background load hits both alike;
  nothing but evaluation inside the timed windows. pyresin's timed window is its writes of
  the source values (how its user feeds points) plus ``full_update()``; the wait for the
  asynchronous delivery of the writes (0.01 s + 2.5 us per point, a few times the latency
  measured) is not timed. Results are compared to ours after timing (max |difference|).
- CPU-time figures (``time.process_time``, all threads) are secondary lines; pyresin is
  single-threaded, ours uses ``--threads`` NumPy workers (default: all cores).

Optional secondary lines: ``--pyresin-chunk N`` also runs pyresin with at most N points per
``full_update`` (pyresin is faster per point at small ``value_size``), and
``--class-as-source`` the old strawman (class atoms declared as pyresin sources, so pyresin
enumerates thousands of models) on a ``--pyresin-points`` subset; neither is the last line.
The last line is the ratio of points/s (ours with input validation on / pyresin, class as
fact), or ours' points/s without pyresin.

    .venv/bin/pip install pyresin==0.2.0      # optional anchor (pyproject extra `bench`)
    .venv/bin/python tools/bench_resin.py [--points 1000000] [--repeats 3] [--threads N]
        [--pyresin-chunk N] [--class-as-source [--pyresin-points 5000]]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import sys
import tempfile
import time

import numpy as np
import torch  # noqa: F401  (imported as in the TraCS pipeline: the evaluator then uses torch's vectorised erfc)

from tracs_plugins.resin import load_rules
from tracs_plugins.resources import rules_path
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import AGENT_CLASSES, CONTEXT_ATOMS, SourceKind

RULES = rules_path("all")  # the shipped conjunction of the paper's seven programs
#: declared by the rules, simplified away by ours (its value cannot change the result); pyresin needs it written
UNUSED_SOURCE = "approaches(vehicle)"


def random_sources(atoms: dict[str, SourceKind], n: int, seed: int) -> tuple[dict, np.ndarray]:
    """(sources, class index per point): uniformly mixed agent classes; distances 0-20 m with
    std 0.1-2 m; speeds -10..60."""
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
    return out, classes


def to_pyresin_dialect(text: str, class_fact: str | None = None) -> str:
    """The rules in pyresin 0.2.0's dialect.

    pyresin has no <= / >=: ``a <= t`` becomes ``not a_gt_t`` with ``a_gt_t if a > t``
    (``>=`` likewise; exact for numbers, and for densities P(X <= t) = P(X < t)). With
    ``class_fact`` (e.g. ``"is_bus"``) the program states that class as a fact and leaves the
    other class atoms undeclared, i.e. false; without it all class atoms are declared as
    Probability sources (the class-as-source variant).
    """
    helpers: list[str] = []

    def rewrite(m: re.Match) -> str:
        atom, op, value = m.group(1), m.group(2), m.group(3)
        strict = ">" if op == "<=" else "<"
        name = re.sub(r"\W+", "_", atom).strip("_") + ("_gt_" if op == "<=" else "_lt_") + value.replace(".", "p")
        helpers.append(f"{name} if {atom} {strict} {value}.")
        return f"not {name}"

    body = re.sub(r"([a-z_]+(?:\([a-z_]+\))?)\s*(<=|>=)\s*([0-9]+(?:\.[0-9]+)?)", rewrite, text)
    if class_fact is None:
        context = [f'{key} <- source("/context/{key}", Probability).' for key in CONTEXT_ATOMS]
    else:
        context = [f"{class_fact}."]
    return "\n".join(context + list(dict.fromkeys(helpers))) + "\n" + body


def compile_pyresin(text: str, value_size: int):
    """(engine, number of stable models of the target) -- the count parsed from pyresin's verbose
    output, which its native code prints to file descriptor 1 (captured here, not shown)."""
    from resin import Resin

    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+") as capture:
        os.dup2(capture.fileno(), 1)
        try:
            engine = Resin.compile(text, value_size=value_size, verbose=True)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        capture.seek(0)
        found = re.findall(r"formula over (\d+) models", capture.read())
    return engine, (int(found[-1]) if found else -1)


def gather(value, rows: np.ndarray):
    return Normal(value.mean[rows], value.std[rows]) if isinstance(value, Normal) else value[rows]


def pyresin_jobs(programs: list[tuple[str, np.ndarray]], sources: dict, chunk: int | None) -> tuple[list, list]:
    """Compile (untimed) and slice the inputs (untimed) for pyresin passes.

    ``programs``: (program text, rows of the points it evaluates). Each program's rows are split
    into chunks of at most ``chunk`` points (None: all at once); one engine per distinct chunk
    size. Returns (jobs, stable-model count per program); a job is (circuit, writers, rows, data).
    """
    jobs, models = [], []
    for text, rows in programs:
        engines: dict[int, tuple] = {}
        count = 0  # no points: nothing compiled
        step = chunk or max(len(rows), 1)
        for start in range(0, len(rows), step):
            part = rows[start:start + step]
            if len(part) not in engines:
                engine, count = compile_pyresin(text, len(part))
                declared = set(re.findall(r'^(\S+) <- source\("([^"]+)"', text, flags=re.M))
                writers = {key: engine.make_writer(topic) for key, topic in declared}
                engines[len(part)] = (engine.get_reactive_circuit(), writers, count)
            circuit, writers, count = engines[len(part)]
            jobs.append((circuit, writers, part, {key: gather(sources[key], part) for key in writers}))
        models.append(count)
    return jobs, models


def delivery_wait(points: int) -> float:
    """Seconds to let pyresin deliver the writes of one job (measured: ~0.1 s for 16 x 200,000 values)."""
    return 0.01 + 2.5e-6 * points


def pyresin_pass(jobs: list, out: np.ndarray) -> tuple[float, float]:
    """One pass over all jobs: (wall seconds, CPU seconds) of the writes + ``full_update()``;
    the results land in ``out`` (outside the timed windows)."""
    wall = cpu = 0.0
    for circuit, writers, rows, data in jobs:
        t0, c0 = time.perf_counter(), time.process_time()
        for key, value in data.items():
            if isinstance(value, Normal):
                writers[key].write("normal", [value.mean, value.std])
            else:
                writers[key].write(value)
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        time.sleep(delivery_wait(len(rows)))  # writers deliver asynchronously; the wait is not timed
        t0, c0 = time.perf_counter(), time.process_time()
        result = circuit.full_update()["/landscape"]
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        out[rows] = result
    return wall, cpu


def ours_pass(program, sources: dict, threads: int | None, validate: bool) -> tuple[float, float, np.ndarray]:
    t0, c0 = time.perf_counter(), time.process_time()
    result = program.evaluate(sources, threads=threads, validate=validate)
    return time.perf_counter() - t0, time.process_time() - c0, result


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds / 1e6:.2f} M" if n / seconds >= 1e6 else f"{n / seconds:,.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3, help="timed passes per side (best taken), same for both")
    parser.add_argument("--threads", type=int, default=None, help="NumPy worker threads of ours (default: all cores)")
    parser.add_argument("--pyresin-chunk", type=int, default=None,
                        help="secondary line: pyresin also with at most this many points per full_update")
    parser.add_argument("--class-as-source", action="store_true",
                        help="secondary line: the old variant with class atoms as pyresin sources")
    parser.add_argument("--pyresin-points", type=int, default=5_000,
                        help="subset of the points for --class-as-source (pyresin enumerates thousands of models)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    cores = len(os.sched_getaffinity(0))
    load = os.getloadavg()
    program = load_rules(RULES)
    sources, classes = random_sources(program.required_atoms, args.points, args.seed)
    counts = np.bincount(classes, minlength=len(AGENT_CLASSES))
    print(f"program: {RULES.name}, {len(program.required_atoms)} source atoms, {args.points:,} points, "
          f"5 agent classes mixed uniformly ({', '.join(f'{c} {k:,}' for c, k in zip(AGENT_CLASSES, counts, strict=True))})")
    print(f"load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (1/5/15 min) on {cores} cores")

    # pyresin: compile and prepare its inputs (untimed, like ours' load_rules)
    try:
        import resin  # noqa: F401
    except ImportError:
        resin_ok = False
    else:
        resin_ok = True
    variants: dict[str, tuple[list, list, np.ndarray]] = {}  # name -> (jobs, models, rows covered)
    if resin_ok:
        text = RULES.read_text()
        feed = {key: value for key, value in sources.items() if key not in CONTEXT_ATOMS}
        feed[UNUSED_SOURCE] = np.full(args.points, 0.5)
        t0 = time.perf_counter()
        by_class = [np.flatnonzero(classes == c) for c in range(len(AGENT_CLASSES))]
        partition_s = time.perf_counter() - t0
        programs = [(to_pyresin_dialect(text, f"is_{c}"), rows) for c, rows in zip(AGENT_CLASSES, by_class, strict=True)]
        everything = np.arange(args.points)
        variants["fact"] = (*pyresin_jobs(programs, feed, None), everything)
        if args.pyresin_chunk:
            variants["chunk"] = (*pyresin_jobs(programs, feed, args.pyresin_chunk), everything)
        if args.class_as_source:
            subset = np.arange(min(args.pyresin_points, args.points))
            with_class = feed | {key: (classes == AGENT_CLASSES.index(c)).astype(np.float64)
                                 for key, c in CONTEXT_ATOMS.items()}
            variants["source"] = (*pyresin_jobs([(to_pyresin_dialect(text), subset)], with_class, None), subset)
        print("pyresin programs: one per class, the class as a fact (e.g. `is_bus.`), other class atoms "
              "undeclared (false); stable models: "
              + ", ".join(f"{c} {m:,}" for c, m in zip(AGENT_CLASSES, variants["fact"][1], strict=True))
              + f"; partition by class {partition_s * 1e3:.0f} ms (not timed)")

    # warm-up (untimed), then interleaved timed repeats, best of each
    sides = {"raw": (program, False), "ours": (program, True)}
    outs = {name: np.full(args.points, np.nan) for name in variants}
    for prog, validate in sides.values():
        ours_pass(prog, sources, args.threads, validate)
    for name, (jobs, _, _) in variants.items():
        pyresin_pass(jobs, outs[name])
    best = {name: (float("inf"), float("inf")) for name in [*sides, *variants]}
    for _ in range(args.repeats):
        for name, (prog, validate) in sides.items():
            wall, cpu, _ = ours_pass(prog, sources, args.threads, validate)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
        for name, (jobs, _, _) in variants.items():
            wall, cpu = pyresin_pass(jobs, outs[name])
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))

    # everything below is outside the timed windows
    n = args.points
    for name, label in (("raw", "validate=False"), ("ours", "validate=True (default)")):
        print(f"tracs resin, numpy, {label}: {rate(n, best[name][0])} points/s "
              f"({rate(n, best[name][1])} points per CPU-second), warm, best of {args.repeats}, "
              f"threads={args.threads or cores}")
    load_end = os.getloadavg()
    print(f"load average at end: {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f}; "
          f"peak memory (RSS) {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.1f} GiB")
    if max(load[0], load_end[0]) > cores:
        print(f"note: load average above {cores} cores: wall-clock figures of both sides are depressed "
              f"(their repeats are interleaved, so the ratio less so)")
    if not resin_ok:
        print("pyresin not installed (.venv/bin/pip install pyresin==0.2.0): no ratio")
        print(f"{n / best['ours'][0]:.0f} points/s")
        return
    reference = program.evaluate(sources)
    ours_wall, ours_cpu = best["ours"]

    def diff(name: str) -> float:
        rows = variants[name][2]
        return float(np.max(np.abs(outs[name][rows] - reference[rows])))

    if "source" in variants:
        m = len(variants["source"][2])
        wall, cpu = best["source"]
        print(f"secondary, NOT the fair anchor -- pyresin with the class atoms as Probability sources "
              f"({variants['source'][1][0]:,} stable models), first {m:,} points, warm, best of {args.repeats}: "
              f"{rate(m, wall)} points/s ({rate(m, cpu)} points per CPU-second); max |difference| to ours "
              f"{diff('source'):.1e}; ours is {(n / ours_wall) / (m / wall):,.0f}x faster per wall-second")
    if "chunk" in variants:
        wall, cpu = best["chunk"]
        print(f"secondary -- pyresin, class as fact, at most {args.pyresin_chunk:,} points per full_update, "
              f"warm, best of {args.repeats}: {rate(n, wall)} points/s ({rate(n, cpu)} points per CPU-second); "
              f"max |difference| to ours {diff('chunk'):.1e}; ours is {wall / ours_wall:,.0f}x faster")
    wall, cpu = best["fact"]
    per_class = []
    for c, rows in zip(AGENT_CLASSES, by_class, strict=True):
        per_class.append(f"{c} {np.max(np.abs(outs['fact'][rows] - reference[rows]), initial=0.0):.1e}")
    print(f"pyresin 0.2.0, one program per class, class as fact, value_size = the class's points, writes + "
          f"full_update timed, warm, best of {args.repeats}: {rate(n, wall)} points/s "
          f"({rate(n, cpu)} points per CPU-second, CPU/wall {cpu / wall:.2f}); max |difference| to ours "
          f"{diff('fact'):.1e} ({', '.join(per_class)})")
    print(f"speed-up per CPU-second (secondary): {cpu / ours_cpu:,.0f}x")
    print(f"speed-up vs pyresin 0.2.0 (class as fact, one program per class, both warm, "
          f"same {n:,} points): {wall / ours_wall:,.0f}x")


if __name__ == "__main__":
    main()
