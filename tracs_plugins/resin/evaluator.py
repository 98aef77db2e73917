"""Batched evaluation of compiled targets over source arrays (NumPy or torch).

Context atoms (``is_bus``, ...) that are exactly 0/1 for a group of points select a
circuit specialised to that agent class: the diagram is restricted on them (they are
at its top), so each point only pays for the rules that apply to its class. Several
classes mixed in one chunk share every common sub-circuit and are merged with a
select. Fractional context values fall back to the unspecialised circuit, where they
act as Bernoulli probabilities: the result is exact either way.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from tracs_plugins.sources import DISTRIBUTIONS
from tracs_plugins.vocabulary import SourceKind

from .circuit import DiagramArithmetic, Expressions, Tape
from .compiler import CompiledDiagram
from .errors import Diagnostic, ResinEvaluationError, ResinGroundingError
from .evaluator_inputs import (
    GENERAL,
    common_shape,
    context_codes,
    distribution_problem,
    is_torch,
    slice_points,
    torch_intra_op_threads,
)
from .grounder import GroundingLimits

__all__ = ["Evaluator", "DEFAULT_CHUNK"]

DEFAULT_CHUNK = 1 << 16
#: Largest |sum of a Categorical source's probabilities - 1| accepted at a point.
CATEGORICAL_TOLERANCE = 1e-6
_FORM = {SourceKind.DENSITY: ": give Normal(mean, std) or another distribution",
         SourceKind.CATEGORICAL: ": one probability array per category"}


class Evaluator:
    """Plans (tapes) per target and per set of context codes, built lazily and cached."""

    categorical_tolerance = CATEGORICAL_TOLERANCE

    def __init__(self, diagram: CompiledDiagram, limits: GroundingLimits, path: str | None = None,
                 parameters: Mapping[int, str] | None = None) -> None:
        self.diagram = diagram
        self.limits = limits
        self.path = path
        self.exprs = Expressions()
        self.arith = DiagramArithmetic(diagram, self.exprs, parameters)
        self._parametric: Evaluator | None = None
        self._plans: dict[tuple[str, tuple[int, ...]], Tape] = {}
        self._ctx_keys: dict[str, list[str]] = {}  # target -> its context atoms (evaluate_flat)
        self._roots: dict[tuple[str, int], int] = {}
        self._lock = threading.Lock()
        self.required: dict[str, dict[str, SourceKind]] = {}
        self.context: dict[str, list[int]] = {}  # target -> context variables it depends on
        for target, root in diagram.roots.items():
            support = sorted(diagram.mdd.support(root))
            self.required[target] = {key: diagram.sources[key] for v in support for key in diagram.variables[v].atoms}
            if parameters is not None:  # clause weights are inputs too (see with_parameters)
                self.required[target].update({parameters[diagram.variables[v].clause]: SourceKind.PROBABILITY
                                              for v in support if diagram.variables[v].role == "clause"})
            self.context[target] = [v for v in support if diagram.variables[v].role == "context"]

    def with_parameters(self, names: Mapping[int, str]) -> Evaluator:
        """The same diagrams with each clause weight an input named ``names[clause index]``.

        A separate evaluator (its own expressions and plans, built once and cached), so the
        default circuits keep their folded constants and their numbers bit for bit.
        """
        if self._parametric is None:
            sources = dict(self.diagram.sources) | {name: SourceKind.PROBABILITY for name in names.values()}
            self._parametric = Evaluator(replace(self.diagram, sources=sources), self.limits, self.path, dict(names))
        return self._parametric

    # -- plans -------------------------------------------------------------------------
    def root_expr(self, target: str, code: int) -> int:
        key = (target, code)
        found = self._roots.get(key)
        if found is None:
            root = self.diagram.roots[target]
            if code != GENERAL:
                ctx = self.context[target]
                root = self.diagram.mdd.restrict(root, {v: (code >> i) & 1 for i, v in enumerate(ctx)})
            found = self.arith.expr(root)
            self._roots[key] = found
        return found

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_lock")  # plans are rebuilt lazily after unpickling (e.g. in DataLoader workers)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def plan(self, target: str, codes: tuple[int, ...]) -> Tape:
        key = (target, codes)
        tape = self._plans.get(key)
        if tape is not None:
            return tape
        with self._lock:  # worker threads may ask for the same new plan; building mutates shared tables
            return self._build_plan(target, codes)

    def _build_plan(self, target: str, codes: tuple[int, ...]) -> Tape:
        key = (target, codes)
        tape = self._plans.get(key)
        if tape is None:
            tape = Tape.build(self.exprs, [self.root_expr(target, c) for c in codes])
            if tape.size > self.limits.max_circuit_ops:
                raise ResinGroundingError(Diagnostic(
                    f"the circuit for '{target}' has {tape.size} operations, more than "
                    f"{self.limits.max_circuit_ops}", path=self.path, code="circuit-limit",
                    hint="split the program into smaller targets or raise GroundingLimits.max_circuit_ops"))
            self._plans[key] = tape
        return tape

    # -- inputs --------------------------------------------------------------------------
    def check_inputs(self, target: str, sources: Mapping[str, Any]) -> dict[str, Any]:
        required = self.required[target]
        missing = [k for k in required if k not in sources]
        if missing:
            listed = ", ".join(f"'{k}' ({required[k].value}{_FORM.get(required[k], '')})" for k in missing)
            raise ResinEvaluationError(Diagnostic(
                f"missing values for {len(missing)} required atom(s) of target '{target}': {listed}",
                path=self.path, code="missing-atoms",
                hint="CompiledProgram.required_atoms lists every atom the program needs"))
        out: dict[str, Any] = {}
        for key, kind in required.items():
            value = sources[key]
            is_dist = isinstance(value, DISTRIBUTIONS)
            if kind is SourceKind.DENSITY:
                if not is_dist:
                    raise ResinEvaluationError(Diagnostic(
                        f"atom '{key}' is a Density source and needs Normal(mean, std) (or LogNormal, Exponential, "
                        f"Uniform), got {type(value).__name__}", path=self.path, code="wrong-source-form",
                        hint="from tracs_plugins.sources import Normal; pass Normal(mean_array, std_array) "
                             "(std 0 for an exact value), or LogNormal, Exponential, Uniform"))
                out[key] = type(value)(*value)
            else:
                if is_dist:
                    raise ResinEvaluationError(Diagnostic(
                        f"atom '{key}' is a {kind.value} source and needs an array, got a {type(value).__name__}",
                        path=self.path, code="wrong-source-form",
                        hint="only Density sources take distributions"))
                out[key] = value
        return out

    # -- evaluation ------------------------------------------------------------------------
    def evaluate(self, target: str, sources: Mapping[str, Any], validate: bool = True,
                 chunk_size: int = DEFAULT_CHUNK, threads: int | None = None) -> Any:
        values = self.check_inputs(target, sources)
        leaves = [x for v in values.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
        given = [x for v in sources.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
        if not any(is_torch(x) for x in leaves) and any(is_torch(x) for x in given):
            # torch in -> torch out even when the target needs none of the tensors given
            import torch

            device = next(x for x in given if is_torch(x)).device
            result = torch.as_tensor(self.evaluate_numpy(target, values, validate, chunk_size, threads),
                                     device=device)
        elif any(is_torch(x) for x in leaves):
            from .evaluate_torch import evaluate_torch

            result = evaluate_torch(self, target, values, validate, chunk_size, threads)
        else:
            result = self.evaluate_numpy(target, values, validate, chunk_size, threads)
        # A target that needs few (or no) atoms still answers in the shape of all given sources.
        shape = common_shape(sources)
        if shape is not None and tuple(result.shape) != shape:
            try:
                if is_torch(result):
                    import torch

                    result = torch.broadcast_to(result, shape)
                else:
                    result = np.broadcast_to(result, shape).copy()
            except (ValueError, RuntimeError):
                pass  # extra, unrelated arrays: keep the shape of the required ones
        return result

    def evaluate_numpy(self, target: str, values: dict[str, Any], validate: bool, chunk_size: int,
                       threads: int | None) -> np.ndarray:
        typed = [x for v in values.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))
                 if isinstance(x, np.ndarray | np.generic) and np.issubdtype(x.dtype, np.floating)]
        arrays: dict[str, Any] = {}
        for key, v in values.items():
            arrays[key] = type(v)(*(np.asarray(x) for x in v)) if isinstance(v, DISTRIBUTIONS) else np.asarray(v)
        leaves = [x for v in arrays.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
        try:
            shape = np.broadcast_shapes(*(x.shape for x in leaves)) if leaves else ()
        except ValueError as exc:
            shapes = ", ".join(f"'{k}': {tuple(np.shape(v[0] if isinstance(v, DISTRIBUTIONS) else v))}"
                               for k, v in arrays.items())
            raise ResinEvaluationError(Diagnostic(f"source arrays do not broadcast to one shape ({shapes})",
                                                  path=self.path, code="shape",
                                                  hint="give every atom the same shape, e.g. [K, T]")) from exc
        # float32 only if every typed float input is float32 (Python scalars do not promote)
        dtype = np.float32 if typed and all(x.dtype == np.float32 for x in typed) else np.float64
        n = int(np.prod(shape, dtype=np.int64))

        def flat(x: np.ndarray) -> Any:
            if x.size == 1:  # numpy scalars (not Python floats): they keep .min()/.max() and the dtype
                return x.reshape(()).astype(dtype if x.dtype.kind == "f" else x.dtype)[()]
            if x.size == n:
                return x.reshape(-1)
            return np.broadcast_to(x, shape).reshape(-1)

        env = {k: type(v)(*(flat(x) for x in v)) if isinstance(v, DISTRIBUTIONS) else flat(v)
               for k, v in arrays.items()}
        out = np.empty(n, dtype=dtype)
        if n == 0:
            return out.reshape(shape)
        ctx_keys = [self.diagram.variables[v].key for v in self.context[target]]
        starts = list(range(0, n, chunk_size))
        threads = threads or min(len(os.sched_getaffinity(0)), 8)
        threads = max(1, min(threads, len(starts)))
        size = min(chunk_size, n)
        per = -(-len(starts) // threads)
        per_worker = [starts[i * per:(i + 1) * per] for i in range(threads) if starts[i * per:(i + 1) * per]]

        def work(chunk_starts: list[int]) -> None:
            registers: list[np.ndarray] = []
            if validate:  # one pass over the worker's whole block: two reductions per input, not per chunk
                lo, hi = chunk_starts[0], min(chunk_starts[-1] + size, n)
                self.validate(env if (lo, hi) == (0, n) else {k: slice_points(v, lo, hi) for k, v in env.items()})
            for start in chunk_starts:
                stop = min(start + size, n)
                chunk = env if (start, stop) == (0, n) else {k: slice_points(v, start, stop) for k, v in env.items()}
                self.run_chunk(target, chunk, ctx_keys, registers, size, out[start:stop], dtype)

        if len(per_worker) == 1:
            with torch_intra_op_threads(1):
                work(starts)
            return out.reshape(shape)
        # Once torch is imported, Normal CDFs use its erfc kernel. This pool is the parallelism,
        # so torch's intra-op (OpenMP) team is set to one thread meanwhile, then restored: its
        # spinning workers otherwise compete with the pool (measured on 2 cores: 1 worker with
        # torch's 2 threads ran 0.3 M points per CPU-second, with 1 thread 10 M).
        with torch_intra_op_threads(1), ThreadPoolExecutor(threads) as pool:
            for future in [pool.submit(work, chunk_starts) for chunk_starts in per_worker]:
                future.result()
        return out.reshape(shape)

    def evaluate_flat(self, target: str, env: Mapping[str, Any], n: int) -> Any:
        """P(target) for ``n`` points given flat float64 arrays (or scalars, or ``Normal`` of
        them) that their producer already checked (e.g. the StaR Map's own outputs).

        For per-frame callers with a few hundred points, where the checks, copies and the
        thread pool of :meth:`evaluate` cost more than the circuit: one chunk, no checks, the
        same tape and operations (so the same numbers). Context atoms given as 0/1 scalars
        select the specialised circuit without a per-point pass.
        """
        ctx_keys = self._ctx_keys.get(target)
        if ctx_keys is None:
            ctx_keys = self._ctx_keys[target] = [self.diagram.variables[v].key for v in self.context[target]]
        out = np.empty(n, dtype=np.float64)
        self.run_chunk(target, env, ctx_keys, [], max(n, 1), out, np.float64)
        return out

    def run_chunk(self, target: str, chunk: dict[str, Any], ctx_keys: list[str], registers: list[np.ndarray],
                  size: int, out: np.ndarray, dtype: Any) -> None:
        from .backend_numpy import run_tape

        m = out.shape[0]
        codes, present = context_codes(chunk, ctx_keys, m)
        tape = self.plan(target, present)
        while len(registers) < tape.n_registers:
            registers.append(np.empty(size, dtype=dtype))
        results = run_tape(tape, chunk, registers, m)
        if len(present) == 1:
            out[...] = results[0]
            return
        lookup = np.zeros(int(max(present)) + 1, dtype=np.intp)
        lookup[list(present)] = np.arange(len(present))
        choices = [np.broadcast_to(np.asarray(r, dtype=out.dtype), out.shape) for r in results]
        np.choose(lookup.take(codes), choices, out=out)

    def validate(self, env: dict[str, Any]) -> None:
        """Range checks by min/max reductions (NaN propagates through both, so it fails too)."""
        for key, value in env.items():
            kind = self.diagram.sources[key]
            if kind is SourceKind.DENSITY:
                problem = distribution_problem(value)
                if problem:
                    self._bad(key, problem)
            elif kind is SourceKind.NUMBER:
                if np.isnan(value.min()):
                    self._bad(key, "numbers must not be NaN")
            else:
                lo, hi = value.min(), value.max()
                if not (lo >= 0 and hi <= 1):
                    self._bad(key, f"probabilities must lie in [0, 1] (got min {lo:g}, max {hi:g})")
        for categories in self.categorical_groups(env):
            total = sum(np.asarray(env[c], dtype=np.float64) for c in categories)
            self.check_categorical_sum(categories, float(np.max(np.abs(total - 1.0))) if np.size(total) else 0.0)

    def check_categorical_sum(self, categories: tuple[str, ...], worst: float) -> None:
        """Refuse category probabilities whose sum is off 1 by more than the tolerance (both backends)."""
        if not worst <= self.categorical_tolerance:
            raise ResinEvaluationError(Diagnostic(
                f"the probabilities of the Categorical source {{{', '.join(categories)}}} must sum to 1 at every "
                f"point (largest deviation {worst:.3g}, tolerance {self.categorical_tolerance:g})", path=self.path,
                code="categorical-sum",
                hint="give one array per category atom, exactly one category being true: normalise them"))

    def categorical_groups(self, env: Mapping[str, Any]) -> list[tuple[str, ...]]:
        """The categories of every Categorical variable whose values ``env`` holds."""
        return [v.categories for v in self.diagram.variables if v.role == "categorical" and v.categories[0] in env]

    def _bad(self, key: str, what: str) -> None:
        raise ResinEvaluationError(Diagnostic(f"invalid values for atom '{key}': {what}", path=self.path,
                                              code="invalid-values",
                                              hint="check the StaR Map output for this atom, or pass validate=False"))
