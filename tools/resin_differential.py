"""Differential check: Resin programs through this engine and pyresin 0.2.0 on the same random inputs.

For every program (``.resin`` / ``.re`` files, or directories of them) both engines compile the
text unchanged; the same random values are drawn for every source the program declares and fed
to both (pyresin through its writers, ``value_size`` = the points of one round; ours in one
``evaluate`` call per target and round); every target is compared point by point. Each program
gets one class:

- ``agree``: every target within ``--tolerance`` (1e-6) at every point;
- ``DISAGREE``: the largest difference, the target and the input at the worst point;
- ``refused-by-us`` / ``refused-by-pyresin`` / ``refused-by-both``: the engine's error (ours:
  its diagnostic code). A refusal by us of a program pyresin runs is *allowed* only for the two
  cases where pyresin silently makes an atom false: an atom nothing defines (``undefined-atom``)
  and a density used as a boolean (``numeric-as-boolean`` on a Density source; a Number used as
  a boolean counts with it, pyresin makes it false for the same reason);
- ``equality-only``: the engines differ only at points where a Number source equals one of
  the program's thresholds: pyresin reads ``x < t`` as true at ``x == t``, this engine as
  false (``x <= t`` is true); documented in docs/resin.md, not a failure unless
  ``--strict-equality``;
- ``timeout``: an engine ran past ``--timeout`` (which one is named).

Inputs, per source kind: Probability uniform in [0, 1] with exact 0s and 1s; Boolean one value
per round (pyresin's BooleanWriter writes one bool to every slot), rounds cover the assignments;
Number spread around the program's thresholds, 30 % exactly at a threshold, 20 % within 1e-6..1
of one; Density in each of pyresin's four families (normal, lognormal, exponential, uniform: one
round each) around the thresholds; Categorical vectors summing to 1 (Dirichlet, 20 % one-hot).
Atoms our engine binds from its vocabulary that the program never declares (``is_pedestrian``)
get 0: pyresin treats an undeclared atom as false. A density family our engine has no class for
(``tracs_plugins.sources``) is skipped for ours and listed: such programs fail the check too.

Exit status 1 on any disagreement (``equality-only`` too with ``--strict-equality``), on any refusal by us (or refused density family) of a program
pyresin runs other than the two allowed cases, or on a timeout of ours; 0 otherwise.

    python tools/resin_differential.py /work/heldout [--points 2000] [--seed 0] [--json OUT]
        [--timeout 120] [--tolerance 1e-6] [--families normal,lognormal,exponential,uniform]
        [--no-exact-thresholds]

Run from the checkout whose engine is checked (``tracs_plugins`` is imported from the cwd /
PYTHONPATH). pyresin (``pip install pyresin==0.2.0``, the ``dev`` extra) must be installed.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing
import os
import re
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

TOLERANCE = 1e-6
SUFFIXES = (".resin", ".re")
FAMILIES = ("normal", "lognormal", "exponential", "uniform")
#: our classes for pyresin's density families (first found in tracs_plugins.sources wins); their
#: constructor takes pyresin's parameter list in pyresin's order
OUR_FAMILY_CLASSES = {"normal": ("Normal",), "lognormal": ("LogNormal", "Lognormal"),
                      "exponential": ("Exponential",), "uniform": ("Uniform",)}
CLASSES = ("agree", "equality-only", "DISAGREE", "refused-by-us", "refused-by-pyresin", "refused-by-both", "timeout", "crash")

_NUM = r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_OP = r"(?:<=|>=|==|!=|<|>)"
_SOURCE = re.compile(r'(\{[^{}]*\}|[a-z_]\w*(?:\s*\([^()]*\))?)\s*<-\s*source\(\s*"([^"]*)"\s*,\s*(\w+)\s*\)')
_THRESHOLD = re.compile(rf"{_OP}\s*({_NUM})|(?<![\w.])({_NUM})\s*{_OP}")


class Refusal(Exception):
    """An engine refused the program (or its inputs): which engine, a short code, the message."""

    def __init__(self, engine: str, code: str, message: str, allowed: bool = False) -> None:
        super().__init__(f"{engine}: {code}: {message}")
        self.engine, self.code, self.message, self.allowed = engine, code, message, allowed


@dataclass(frozen=True)
class Decl:
    """A source line as pyresin reads it: its atoms (several for Categorical), topic and kind."""

    atoms: tuple[str, ...]
    topic: str
    kind: str


@dataclass
class Round:
    """One batch of points: what each pyresin writer is sent, and the same values for ours."""

    n: int
    family: str
    booleans: dict[str, bool]
    writes: list[tuple[Decl, Any]]  # (decl, value): array, bool, (family, [params]) or [k, n] matrix
    ours: dict[str, Any]  # atom key -> array or density object


@dataclass
class Record:
    """The verdict on one program (``--json`` writes a list of these)."""

    name: str
    path: str
    cls: str = ""
    max_diff: float | None = None
    worst: dict | None = None
    ours_error: dict | None = None
    pyresin_error: dict | None = None
    allowed_refusal: bool = False
    points: int = 0
    rounds: int = 0
    targets: list[str] = field(default_factory=list)
    refused_families: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    #: DISAGREE only where a Number source sits exactly on a threshold (the equality semantics differ)
    only_at_thresholds: bool = False


# -- reading the program the way pyresin does -------------------------------------------------------
def strip_comments(text: str) -> str:
    """The text without ``# ...`` line comments and ``/* ... */`` blocks (strings kept)."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r'#[^\n"]*(?=\n|$)', "", text)


def _canonical(atom: str) -> str:
    return re.sub(r"\s+", "", atom)


def declarations(text: str) -> list[Decl]:
    """Every ``atom <- source("/topic", Kind).`` line (``{a, b} <- ...`` for Categorical)."""
    out = []
    for head, topic, kind in _SOURCE.findall(strip_comments(text)):
        if head.startswith("{"):
            atoms = tuple(_canonical(a) for a in head[1:-1].split(",") if a.strip())
        else:
            atoms = (_canonical(head),)
        out.append(Decl(atoms, topic, kind))
    return out


def thresholds(text: str) -> list[float]:
    """Every number compared with something in the program (both orders), sorted."""
    found = {float(a or b) for a, b in _THRESHOLD.findall(strip_comments(text))}
    return sorted(found)


_ATOM = r"[a-z_]\w*(?:\s*\([^()]*\))?"
_COMPARISON = re.compile(rf"({_ATOM})\s*{_OP}\s*({_NUM})|(?<![\w.])({_NUM})\s*{_OP}\s*({_ATOM})")


def source_thresholds(text: str, decls: list[Decl]) -> dict[str, list[float]]:
    """Each Number/Density source's own thresholds (a variable argument, ``distance(T) > 100``,
    counts for every declared source of that predicate); a source compared with nothing gets all
    of the program's thresholds."""
    numeric = [d.atoms[0] for d in decls if d.kind in ("Number", "Density")]
    found: dict[str, set[float]] = {a: set() for a in numeric}
    for left, t1, t2, right in _COMPARISON.findall(strip_comments(text)):
        atom, value = _canonical(left or right), float(t1 or t2)
        name, _, args = atom.partition("(")
        variable = bool(args) and any(a[:1].isupper() or a[:1] == "_" for a in args.rstrip(")").split(","))
        for source in numeric:
            if source == atom or (variable and source.partition("(")[0] == name):
                found[source].add(value)
    every = thresholds(text)
    return {a: sorted(v) if v else every for a, v in found.items()}


# -- drawing inputs --------------------------------------------------------------------------------
def _numbers(rng: np.random.Generator, n: int, ts: np.ndarray, span: float, exact_ok: bool = True) -> np.ndarray:
    out = rng.uniform(ts.min() - span, ts.max() + span, n)
    u = rng.random(n)
    exact = u < 0.3
    out[exact] = rng.choice(ts, int(exact.sum())) if exact_ok else out[exact]
    near = (u >= 0.3) & (u < 0.5)
    k = int(near.sum())
    out[near] = rng.choice(ts, k) + rng.choice([-1.0, 1.0], k) * 10.0 ** rng.uniform(-6, 0, k)
    return out


def _density(rng: np.random.Generator, n: int, family: str, ts: np.ndarray, span: float) -> list[np.ndarray]:
    centre = rng.choice(ts, n)
    if family == "normal":
        return [_numbers(rng, n, ts, span), np.exp(rng.uniform(np.log(0.01 * span), np.log(span), n))]
    if family == "lognormal":
        return [np.log(np.maximum(np.abs(centre), 0.1)) + rng.normal(0.0, 0.5, n), rng.uniform(0.1, 1.5, n)]
    if family == "exponential":
        return [np.exp(rng.normal(0.0, 0.7, n)) / np.maximum(np.abs(centre), 0.1)]
    low = centre + rng.normal(0.0, 0.3 * span, n) - rng.uniform(0.0, span, n)
    return [low, low + rng.uniform(0.01, 1.0, n) * span]


def _probabilities(rng: np.random.Generator, n: int) -> np.ndarray:
    p = rng.random(n)
    u = rng.random(n)
    p[u < 0.05] = 0.0
    p[(u >= 0.05) & (u < 0.1)] = 1.0
    return p


def _categorical(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    m = rng.dirichlet(np.ones(k), n)
    hot = rng.random(n) < 0.2
    m[hot] = np.eye(k)[rng.integers(0, k, int(hot.sum()))]
    return m.T.copy()  # [k, n]: category by category, as pyresin's CategoricalWriter wants


def our_density(family: str, params: list[np.ndarray]) -> Any:
    """Our density object for pyresin's ``family`` and parameters, or a Refusal if we have none."""
    import tracs_plugins.sources as sources

    for name in OUR_FAMILY_CLASSES[family]:
        cls = getattr(sources, name, None)
        if cls is not None:
            return cls(*params)
    raise Refusal("ours", "density-family", f"no {family} density class in tracs_plugins.sources")


def supported_families() -> list[str]:
    import tracs_plugins.sources as sources

    return [f for f in FAMILIES if any(hasattr(sources, c) for c in OUR_FAMILY_CLASSES[f])]


def draw_rounds(decls: list[Decl], extra_false: list[str], ts_list: list[float] | dict[str, list[float]], points: int,
                seed: int, families: list[str], exact_thresholds: bool = True) -> list[Round]:
    """The rounds of inputs: every Boolean assignment (all if <= 2 Booleans, else 4) times every
    density family (one if no Density source); ``points`` split evenly over them. Without
    ``exact_thresholds`` no Number value is exactly a threshold (the near ones stay). ``ts_list``:
    the thresholds, for all sources or per source atom (:func:`source_thresholds`)."""
    rng = np.random.default_rng(seed)

    def cuts(atom: str) -> tuple[np.ndarray, float]:
        own = ts_list.get(atom, []) if isinstance(ts_list, dict) else ts_list
        ts = np.array(own or [0.0])
        return ts, max(1.0, float(ts.max() - ts.min()), 0.25 * float(np.abs(ts).max()))

    bools = [d.atoms[0] for d in decls if d.kind == "Boolean"]
    if len(bools) <= 2:
        assignments = [dict(zip(bools, combo, strict=True)) for combo in itertools.product([False, True], repeat=len(bools))]
    else:
        assignments = [dict.fromkeys(bools, False), dict.fromkeys(bools, True)]
        assignments += [{b: bool(rng.integers(0, 2)) for b in bools} for _ in range(2)]
    fams = families if any(d.kind == "Density" for d in decls) else ["normal"]
    combos = [(a, f) for a in assignments for f in fams]
    n = max(16, points // len(combos))
    rounds = []
    for assignment, family in combos:
        writes: list[tuple[Decl, Any]] = []
        ours: dict[str, Any] = {key: np.zeros(n) for key in extra_false}
        for d in decls:
            key = d.atoms[0]
            if d.kind == "Probability":
                value = _probabilities(rng, n)
                ours[key] = value
            elif d.kind == "Boolean":
                value = assignment[key]
                ours[key] = np.full(n, float(value))
            elif d.kind == "Number":
                value = _numbers(rng, n, *cuts(key), exact_thresholds)
                ours[key] = value
            elif d.kind == "Density":
                params = _density(rng, n, family, *cuts(key))
                value = (family, params)
                ours[key] = (family, params)  # made into our density object by the engine
            elif d.kind == "Categorical":
                value = _categorical(rng, n, len(d.atoms))
                for i, atom in enumerate(d.atoms):
                    ours[atom] = value[i]
            else:
                continue  # an unknown kind: both engines will say so
            writes.append((d, value))
        rounds.append(Round(n, family, assignment, writes, ours))
    return rounds


# -- the engines -----------------------------------------------------------------------------------
class OursEngine:
    """This checkout's engine (``tracs_plugins.resin``)."""

    name = "ours"

    def compile(self, text: str, path: str) -> Any:
        from tracs_plugins.resin import compile_program
        from tracs_plugins.resin.errors import ResinError

        try:
            return compile_program(text, path)
        except ResinError as exc:
            errors = [d for d in exc.diagnostics if d.is_error] or exc.diagnostics
            code = ",".join(dict.fromkeys(d.code for d in errors))
            raise Refusal("ours", code, " || ".join(d.format() for d in errors) or str(exc)) from exc

    def required(self, program: Any) -> dict[str, str]:
        return {key: getattr(kind, "value", str(kind)) for key, kind in program.required_atoms.items()}

    def topics(self, program: Any) -> dict[str, str]:
        return {program.topics[key]: key for key in program.targets}

    def evaluate(self, program: Any, rnd: Round) -> dict[str, np.ndarray]:
        from tracs_plugins.resin.errors import ResinError

        feed = {key: our_density(*value) if isinstance(value, tuple) else value for key, value in rnd.ours.items()}
        out = {}
        for topic, key in self.topics(program).items():
            try:
                out[topic] = np.asarray(program.evaluate(feed, target=key, threads=1), dtype=np.float64).reshape(-1)
            except ResinError as exc:
                raise Refusal("ours", "evaluation:" + exc.diagnostics[0].code, str(exc).splitlines()[0]) from exc
        return out


class _Capture:
    """File descriptors 1 and 2 into a temporary file (pyresin's native code prints there)."""

    def __enter__(self) -> _Capture:
        sys.stdout.flush()
        sys.stderr.flush()
        self.file = tempfile.TemporaryFile(mode="w+")
        self.saved = (os.dup(1), os.dup(2))
        os.dup2(self.file.fileno(), 1)
        os.dup2(self.file.fileno(), 2)
        return self

    def __exit__(self, *exc: object) -> None:
        os.dup2(self.saved[0], 1)
        os.dup2(self.saved[1], 2)
        os.close(self.saved[0])
        os.close(self.saved[1])
        self.file.seek(0)
        self.text = self.file.read()
        self.file.close()


class PyresinEngine:
    """pyresin 0.2.0 (``import resin``): writers per source, then ``full_update()``."""

    name = "pyresin"
    timeout = 10.0  # seconds to wait for the asynchronous delivery of one round's writes
    #: source topics of every engine compiled in this process: pyresin's IPC channels are named by
    #: topic and outlive their engine, so a second engine on a used topic can receive stale writes
    used_topics: set[str] = set()

    def compile(self, text: str, value_size: int) -> Any:
        from resin import Resin

        topics = {d.topic for d in declarations(text)}
        if topics & PyresinEngine.used_topics:
            raise ValueError(f"source topics {sorted(topics & PyresinEngine.used_topics)} were used by an "
                             "earlier pyresin engine in this process; run each program in its own process "
                             "(run_isolated) or give it unique topics")
        PyresinEngine.used_topics |= topics

        capture = _Capture()
        try:
            with capture:
                engine = Resin.compile(text, value_size=value_size, update_threshold=0.0)
        except BaseException as exc:  # pyo3 turns Rust panics into PanicException (a BaseException)
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            said = [line.strip() for line in capture.text.splitlines() if "error" in line.lower()]
            message = (said[0] + " | " if said else "") + str(exc).splitlines()[0][:300]
            raise Refusal("pyresin", type(exc).__name__, message) from None
        if declarations(text) and not engine.get_names():
            # pyresin skips text it cannot parse without an error (old `Probability(p)` syntax,
            # `//` lines): a program whose every source was dropped is not run, it is emptied
            raise Refusal("pyresin", "dropped-statements", "compiled to a circuit without a single leaf "
                          "although the program declares sources: pyresin skipped its statements")
        return engine

    def evaluate(self, engine: Any, rnd: Round) -> dict[str, np.ndarray]:
        names = engine.get_names()
        index = {name: i for i, name in enumerate(names)}
        exact: list[tuple[int, np.ndarray]] = []  # leaves whose value must equal what was written
        writers = []
        for decl, value in rnd.writes:
            try:
                if decl.kind == "Categorical":
                    writers.append((engine.make_categorical_writer(decl.topic), decl, value))
                else:
                    writers.append((engine.make_writer(decl.topic), decl, value))
            except BaseException as exc:  # a source pyresin dropped (never referenced): nothing to write
                if isinstance(exc, KeyboardInterrupt | SystemExit):
                    raise
                continue
            if decl.kind in ("Probability", "Boolean") and decl.atoms[0] in index:
                exact.append((index[decl.atoms[0]], np.atleast_1d(np.asarray(value, dtype=np.float64))))
            if decl.kind == "Categorical":
                exact += [(index[a], value[i]) for i, a in enumerate(decl.atoms) if a in index]
        moving = [i for i, name in enumerate(names) if name.startswith("u_")]
        before = [v.copy() for v in engine.get_values()]
        for writer, decl, value in writers:
            if decl.kind == "Density":
                writer.write(value[0], [np.ascontiguousarray(p) for p in value[1]])
            elif decl.kind == "Boolean":
                writer.write(bool(value))
            elif decl.kind == "Categorical":
                writer.write(np.ascontiguousarray(value.reshape(-1)))
            else:
                writer.write(np.ascontiguousarray(value))
        circuit = engine.get_reactive_circuit()
        for _ in range(3):
            seen = self._delivered(engine, exact, moving, before)
            result = circuit.full_update()
            after = engine.get_values()
            if all(np.array_equal(a, b) for a, b in zip(seen, after, strict=True)):
                return {topic: np.asarray(v, dtype=np.float64).reshape(-1).copy() for topic, v in result.items()}
        raise Refusal("pyresin", "unstable", "leaf values kept changing while the circuit was evaluated")

    def _delivered(self, engine: Any, exact: list, moving: list[int], before: list) -> list:
        start = time.monotonic()
        last = None
        while True:
            values = [v.copy() for v in engine.get_values()]
            elapsed = time.monotonic() - start
            arrived = all(np.allclose(values[i], want, rtol=0.0, atol=1e-12)
                          for i, want in exact)  # pyresin keeps log-probabilities: equal to ~1e-17
            changed = elapsed > 1.0 or all(not np.array_equal(values[i], before[i]) for i in moving)
            stable = last is not None and all(np.array_equal(a, b) for a, b in zip(values, last, strict=True))
            if arrived and changed and stable:
                return values
            if elapsed > self.timeout:
                raise Refusal("pyresin", "delivery", f"writes not delivered within {self.timeout:.0f} s")
            last = values
            time.sleep(0.005)


# -- one program -----------------------------------------------------------------------------------
def definitions(text: str) -> tuple[set[str], set[str]]:
    """(ground atoms pyresin can make true: declared sources, ground rule heads and facts;
    predicates with a rule head that has a variable, which may define any instance)."""
    atoms = {a for d in declarations(text) for a in d.atoms}
    open_heads: set[str] = set()
    for statement in re.split(r"\.(?!\d)", strip_comments(text)):
        head = re.match(rf"\s*({_ATOM})", statement)
        if head and "->" not in statement and "source(" not in statement:
            atom = _canonical(head.group(1))
            name, _, args = atom.partition("(")
            if args and any(a[:1].isupper() or a[:1] == "_" for a in args.rstrip(")").split(",")):
                open_heads.add(name)
            else:
                atoms.add(atom)
    return atoms, open_heads


def _allowed(refusal: Refusal, decls: list[Decl], text: str) -> bool:
    """Our refusal is one of the two allowed cases (every error it reports is): an atom nothing
    in the program defines (no source line, fact or rule head for that atom; for an atom with a
    variable, nothing for its predicate), or a Density source used as a boolean."""
    density = {a for d in decls if d.kind == "Density" for a in d.atoms}
    number = {a for d in decls if d.kind == "Number" for a in d.atoms}
    atoms, open_heads = definitions(text)

    def undefined(atom: str) -> bool:
        name, _, args = atom.partition("(")
        variable = bool(args) and any(a[:1].isupper() or a[:1] == "_" for a in args.rstrip(")").split(","))
        if variable:
            return name not in open_heads and not any(a.partition("(")[0] == name for a in atoms)
        return atom not in atoms and name not in open_heads

    ok = []
    for code in refusal.code.split(","):
        if code == "density-as-boolean":
            ok.append(True)
        elif code == "undefined-atom":
            found = [_canonical(a) for a in re.findall(r"(?:undefined atom|atom) '([^']+)'", refusal.message)]
            ok.append(bool(found) and all(undefined(a) for a in found))
        elif code == "numeric-as-boolean":  # a Density (the case) or a Number: pyresin makes both false
            found = re.findall(r"numeric atom '([^']+)' used as a boolean", refusal.message)
            ok.append(bool(found) and all(a in density or a in number for a in found))
        else:
            ok.append(False)
    return all(ok)


def _on_threshold(rnd: Round, decls: list[Decl], ts: list[float] | dict[str, list[float]]) -> np.ndarray:
    """Per point: some Number source of the round is exactly one of its thresholds."""
    on = np.zeros(rnd.n, dtype=bool)
    for d in decls:
        if d.kind == "Number":
            own = ts.get(d.atoms[0], []) if isinstance(ts, dict) else ts
            on |= np.isin(rnd.ours[d.atoms[0]], np.array(own or [np.nan]))
    return on


def _point(rnd: Round, i: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in rnd.ours.items():
        if isinstance(value, tuple):
            out[key] = f"{value[0]}({', '.join(f'{float(p[i]):.9g}' for p in value[1])})"
        else:
            out[key] = float(np.asarray(value).reshape(-1)[i])
    return out


def run_program(text: str, name: str, path: str = "", *, points: int = 2000, seed: int = 0,
                tolerance: float = TOLERANCE, ours: OursEngine | None = None,
                pyresin: PyresinEngine | None = None, progress: Any = None,
                families: list[str] | None = None, exact_thresholds: bool = True) -> Record:
    """Compile ``text`` with both engines, feed both the same inputs, compare every target.

    ``families``: the density families to draw (default: pyresin's four; those our engine has no
    class for are dropped and listed in ``refused_families``). ``ours`` / ``pyresin``: the engines
    (a seam for tests: a subclass may return something else)."""
    ours = ours or OursEngine()
    pyresin = pyresin or PyresinEngine()
    start = time.perf_counter()
    rec = Record(name, path)
    decls = declarations(text)
    wanted = list(families or FAMILIES)
    families = [f for f in wanted if f in supported_families()]
    rec.refused_families = [f for f in wanted if f not in families] if any(d.kind == "Density" for d in decls) else []
    declared = {a for d in decls for a in d.atoms}
    program = engine = None
    if progress:
        progress("ours")
    try:
        program = ours.compile(text, path or name)
    except Refusal as exc:
        rec.ours_error = {"code": exc.code, "message": exc.message}
        rec.allowed_refusal = _allowed(exc, decls, text)
    extra: list[str] = []
    if program is not None:
        for key, kind in ours.required(program).items():
            if key in declared:
                continue
            if kind in ("Probability", "Boolean"):
                extra.append(key)
                rec.notes.append(f"{key}: no source line, 0 for ours (false in pyresin)")
            else:
                rec.notes.append(f"{key}: {kind} atom ours needs, not declared for pyresin")
                rec.ours_error = {"code": "undeclared-numeric", "message": f"{key} ({kind}) has no source line"}
                program = None
    cuts = source_thresholds(text, decls)
    rounds = draw_rounds(decls, extra, cuts, points, seed, families or ["normal"], exact_thresholds)
    rec.rounds, rec.points = len(rounds), sum(r.n for r in rounds)
    if progress:
        progress("pyresin")
    try:
        engine = pyresin.compile(text, rounds[0].n)
    except Refusal as exc:
        rec.pyresin_error = {"code": exc.code, "message": exc.message}
    if program is None or engine is None:
        rec.cls = ("refused-by-both" if program is None and engine is None
                   else "refused-by-us" if program is None else "refused-by-pyresin")
        rec.seconds = time.perf_counter() - start
        return rec
    mine: dict[str, list] = {}
    theirs: dict[str, list] = {}
    try:
        for rnd in rounds:
            a = ours.evaluate(program, rnd)
            b = pyresin.evaluate(engine, rnd)
            for topic in set(a) | set(b):
                mine.setdefault(topic, []).append(a.get(topic, np.full(rnd.n, np.nan)))
                theirs.setdefault(topic, []).append(b.get(topic, np.full(rnd.n, np.nan)))
    except Refusal as exc:
        side = "ours_error" if exc.engine == "ours" else "pyresin_error"
        setattr(rec, side, {"code": exc.code, "message": exc.message})
        rec.cls = "refused-by-us" if exc.engine == "ours" else "refused-by-pyresin"
        rec.seconds = time.perf_counter() - start
        return rec
    rec.targets = sorted(mine)
    worst = (-1.0, "", 0)
    for topic in mine:
        x, y = np.concatenate(mine[topic]), np.concatenate(theirs[topic])
        diff = np.abs(x - y)
        diff[np.isnan(diff)] = np.inf
        i = int(np.argmax(diff))
        if diff[i] > worst[0]:
            worst = (float(diff[i]), topic, i)
        if np.isnan(x).all():
            rec.notes.append(f"{topic}: no target of ours")
        if np.isnan(y).all():
            rec.notes.append(f"{topic}: pyresin returned no value")
    rec.max_diff = worst[0]
    if worst[1]:
        topic, i = worst[1], worst[2]
        r, j = divmod(i, rounds[0].n)
        x, y = np.concatenate(mine[topic])[i], np.concatenate(theirs[topic])[i]
        rec.worst = {"target": topic, "ours": float(x), "pyresin": float(y), "round": r,
                     "family": rounds[r].family, "input": _point(rounds[r], j)}
    rec.cls = "agree" if rec.max_diff <= tolerance else "DISAGREE"
    if rec.cls == "DISAGREE":
        on = np.concatenate([_on_threshold(r, decls, cuts) for r in rounds])
        off = np.zeros_like(on)
        for topic in mine:
            d = np.abs(np.concatenate(mine[topic]) - np.concatenate(theirs[topic]))
            off |= ~(d <= tolerance)
        rec.only_at_thresholds = bool(np.all(on[off]))
        if rec.only_at_thresholds:  # the documented difference (docs/resin.md): pyresin's `x < t` holds at t
            rec.notes.append("differs only where a Number source equals a threshold")
            rec.cls = "equality-only"
    rec.seconds = time.perf_counter() - start
    return rec


# -- the command -----------------------------------------------------------------------------------
def discover(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(q for q in p.rglob("*") if q.suffix in SUFFIXES and q.is_file())
        else:
            out.append(p)
    return out


def _child(conn: Any, path: str, points: int, seed: int, tolerance: float, families: list[str] | None,
           exact: bool) -> None:
    text = Path(path).read_text(encoding="utf-8")
    rec = run_program(text, Path(path).name, path, points=points, seed=seed, tolerance=tolerance, families=families,
                      exact_thresholds=exact,
                      progress=lambda stage: conn.send(("stage", stage)))
    conn.send(("done", asdict(rec)))


def run_isolated(path: Path, timeout: float, points: int, seed: int, tolerance: float,
                 families: list[str] | None = None, exact_thresholds: bool = True) -> dict:
    """:func:`run_program` in a fresh (forked) process: pyresin's IPC channels are named by topic and
    outlive an engine, so programs sharing a topic must not share a process; a hang or a crash of an
    engine costs only its program."""
    ctx = multiprocessing.get_context("fork")
    conn, child = ctx.Pipe()
    proc = ctx.Process(target=_child, args=(child, str(path), points, seed, tolerance, families, exact_thresholds),
                       daemon=True)
    proc.start()
    child.close()
    stage, deadline, cls = "start", time.monotonic() + timeout, "timeout"
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not conn.poll(left):
                break
            try:
                kind, payload = conn.recv()
            except EOFError:
                proc.join(5)
                cls = "crash"
                break
            if kind == "done":
                return payload
            stage = payload
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        conn.close()
    rec = Record(path.name, str(path), cls=cls, seconds=timeout if cls == "timeout" else 0.0)
    what = f"ran past {timeout:.0f} s" if cls == "timeout" else f"died (exit code {proc.exitcode})"
    rec.notes.append(f"{stage} {what}")
    side = "pyresin_error" if stage.startswith("pyresin") else "ours_error"
    setattr(rec, side, {"code": cls, "message": what})
    return asdict(rec)


def failures(records: list[dict], strict_equality: bool = False) -> list[dict]:
    """The records that fail the check (see the module docstring)."""
    bad = []
    for r in records:
        if r["cls"] == "DISAGREE" or (strict_equality and r["cls"] == "equality-only"):
            bad.append(r)
        elif r["cls"] == "refused-by-us" and not r["allowed_refusal"]:
            bad.append(r)
        elif r["cls"] in ("timeout", "crash") and r["ours_error"]:
            bad.append(r)
        elif r["cls"] == "agree" and r["refused_families"]:
            bad.append(r)
    return bad


def cause(r: dict) -> str:
    """A short label for why a record fails (or is refused), for the summary's grouping."""
    err = (r.get("ours_error") or {})
    code, message = err.get("code", ""), err.get("message", "")
    if r["cls"] == "equality-only":
        return "documented: a Number exactly at a threshold (pyresin: `x < t` holds at x == t; here not)"
    if r["cls"] == "DISAGREE":
        return "values differ away from thresholds"
    if r["cls"] == "agree":
        return "density families ours lacks: " + "/".join(r["refused_families"]) if r["refused_families"] else "agree"
    if r["cls"] in ("refused-by-pyresin", "refused-by-both"):
        return r["cls"]
    if r["cls"] in ("timeout", "crash"):
        return f"{r['cls']} ({'ours' if r.get('ours_error') else 'pyresin'})"
    if r.get("allowed_refusal"):
        return "allowed: " + ("a Density or Number used as a boolean" if "boolean" in message
                              else "an atom nothing defines")
    if "source-as-head" in code and re.search(r"'is_\w+' is a source atom", message):
        return "`is_<class>.` written as a fact"
    if "unexpected character '{'" in message:
        return "categorical source `{a, b} <- source(...)`"
    if "unexpected character '/'" in message:
        return "`/* ... */` comments (pyresin ignores the text before a statement)"
    if "undefined-atom" in code:
        return "variable over declared non-vocabulary sources"
    if "numeric-as-boolean" in code:
        return "a Number used as a boolean (pyresin: false)"
    if "==" in message or "!=" in message:
        return "`==` / `!=`"
    return f"other ({code})"


def _why(r: dict) -> str:
    if r["cls"] in ("agree", "equality-only", "DISAGREE"):
        text = f"max |diff| {r['max_diff']:.2e}"
        if r["cls"] in ("equality-only", "DISAGREE") and r["worst"]:
            w = r["worst"]
            text += " (only at exact thresholds)" if r.get("only_at_thresholds") else ""
            text += f" at {w['target']}: ours {w['ours']:.6g} pyresin {w['pyresin']:.6g} ({w['family']}) input {w['input']}"
        if r["cls"] == "DISAGREE":
            text += "; " + "; ".join(n for n in r["notes"] if "reproduced" in n)
        if r["refused_families"]:
            text += f"; ours has no {'/'.join(r['refused_families'])} density"
        return text
    parts = []
    if r["ours_error"]:
        parts.append(f"ours [{r['ours_error']['code']}{', allowed' if r['allowed_refusal'] else ''}] "
                     f"{r['ours_error']['message'][:160]}")
    if r["pyresin_error"]:
        parts.append(f"pyresin [{r['pyresin_error']['code']}] {r['pyresin_error']['message'][:160]}")
    return " | ".join(parts) + (f" ({'; '.join(r['notes'])})" if r["cls"] == "timeout" else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="+", help=".resin/.re files or directories of them")
    parser.add_argument("--points", type=int, default=2000, help="points per program (split over its rounds)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tolerance", type=float, default=TOLERANCE)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per program, both engines")
    parser.add_argument("--json", type=Path, default=None, help="write the records here")
    parser.add_argument("--families", default=",".join(FAMILIES),
                        help="density families to draw, comma-separated (default: all four of pyresin's)")
    parser.add_argument("--strict-equality", action="store_true",
                        help="count the documented difference at an exact Number threshold as a failure too")
    parser.add_argument("--no-exact-thresholds", action="store_true",
                        help="no Number value exactly on a threshold (to see what else differs)")
    args = parser.parse_args(argv)

    files = discover(args.paths)
    if not files:
        print("no .resin/.re programs found", file=sys.stderr)
        return 2
    import importlib.util

    if importlib.util.find_spec("resin") is None:  # imported by each program's own process only
        print("pyresin is not installed: pip install pyresin==0.2.0 (the dev extra)", file=sys.stderr)
        return 2
    import tracs_plugins.resin  # noqa: F401  (imported once, before the forks)

    families = [name.strip() for name in args.families.split(",") if name.strip()]
    if not families or set(families) - set(FAMILIES):
        print(f"--families: choose from {', '.join(FAMILIES)}", file=sys.stderr)
        return 2
    records = []
    width = min(64, max(len(f.name) for f in files))
    for f in files:
        exact = not args.no_exact_thresholds
        r = run_isolated(f, args.timeout, args.points, args.seed, args.tolerance, families, exact)
        if r["cls"] in ("equality-only", "DISAGREE"):  # the same inputs once more, in a fresh process: a race would not repeat
            again = run_isolated(f, args.timeout, args.points, args.seed, args.tolerance, families, exact)
            r["notes"].append("reproduced on a second run" if again["cls"] == r["cls"] else
                              f"NOT reproduced: the second run gave {again['cls']} (max |diff| {again['max_diff']})")
        records.append(r)
        print(f"{r['name'][:width]:<{width}}  {r['cls']:<18}  {_why(r)}", flush=True)
    counts = Counter(r["cls"] for r in records)
    allowed = sum(1 for r in records if r["cls"] == "refused-by-us" and r["allowed_refusal"])
    print()
    print(f"{len(records)} programs: " + ", ".join(f"{c} {counts[c]}" for c in CLASSES if counts[c])
          + (f" (refused-by-us: {allowed} allowed cases)" if counts["refused-by-us"] else ""))
    both = [r for r in records if r["cls"] in ("agree", "equality-only", "DISAGREE")]
    if both:
        print(f"both engines run {len(both)}: agree {counts['agree']}, differ only at an exact Number threshold "
              f"{counts['equality-only']} (documented), disagree {counts['DISAGREE']}; "
              f"largest |diff| among agreeing {max((r['max_diff'] for r in both if r['cls'] == 'agree'), default=0):.2e}")
    bad = failures(records, args.strict_equality)
    for r in bad:
        print(f"FAIL {r['name']}: {r['cls']}: {_why(r)}")
    causes = Counter(cause(r) for r in records if r["cls"] != "agree" or r["refused_families"])
    if causes:
        print("by cause: " + "; ".join(f"{c}: {k}" for c, k in causes.most_common()))
    if args.json:
        from tracs_plugins.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(records, indent=1, default=float) + "\n")
    print("check failed" if bad else "check passed: no disagreement (beyond the documented one at an exact Number "
          "threshold), no refusal beyond the two allowed cases")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
