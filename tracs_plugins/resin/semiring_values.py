"""The inputs of the explanation queries and the texts of their facts.

Split out of :mod:`.semirings`, whose max-product and critical-atom passes both start
from here: :func:`prepare` checks the sources and flattens them to float64 points,
:func:`value_weights` gives P(variable = value) per point (numeric sources as the masses
between the program's thresholds), and :func:`describe_value` writes ``variable = value``
as readable text. Torch values are read as NumPy; torch is never imported.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.special import ndtr

from tracs_plugins.sources import DISTRIBUTIONS, Normal

from .compiler import Variable
from .diagram_graph import value_label
from .errors import Diagnostic, ResinEvaluationError
from .program import CompiledProgram

__all__ = ["prepare", "value_weights", "describe_value"]


def _numpy(x: Any) -> np.ndarray:
    if type(x).__module__.startswith("torch"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def prepare(program: CompiledProgram, sources: Mapping[str, Any], target: str | None,
             validate: bool) -> tuple[str, dict[str, Any], tuple[int, ...], int]:
    """(target key, flat float64 env of its atoms, point shape, number of points)."""
    key = program._target(target)
    evaluator = program._evaluator
    values = evaluator.check_inputs(key, sources)
    arrays = {k: type(v)(*(_numpy(x) for x in v)) if isinstance(v, DISTRIBUTIONS) else _numpy(v)
              for k, v in values.items()}
    leaves = [x for v in arrays.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
    given = [x for v in sources.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
    try:
        shape = tuple(np.broadcast_shapes(*(np.shape(x) for x in (leaves or given))))
    except ValueError as exc:
        raise ResinEvaluationError(Diagnostic("source arrays do not broadcast to one shape", path=program.path,
                                              code="shape", hint="give every atom the same shape, e.g. [K, T]")) from exc
    n = int(np.prod(shape, dtype=np.int64))

    def flat(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(x, shape).reshape(-1))

    env = {k: type(v)(*(flat(x) for x in v)) if isinstance(v, DISTRIBUTIONS) else flat(v)
           for k, v in arrays.items()}
    if validate and n:
        evaluator.validate(env)
    return key, env, shape, n


def _below(value: Any, threshold: float, inclusive: bool) -> np.ndarray:
    """P(x below the cut): ``x <= t`` if inclusive else ``x < t`` (as the NumPy backend computes it)."""
    if isinstance(value, Normal):
        with np.errstate(divide="ignore", invalid="ignore"):
            f = ndtr((threshold - value.mean) / value.std)
        # std == 0 at x == t is 0/0: the point mass is below an inclusive cut, not below an exclusive one
        return np.fmin(f, 1.0) if inclusive else np.fmax(f, 0.0)
    if isinstance(value, DISTRIBUTIONS):
        return np.asarray(value.cdf(threshold, inclusive), dtype=np.float64)
    return ((value <= threshold) if inclusive else (value < threshold)).astype(np.float64)


def _pair_below(a: Any, b: Any, inclusive: bool) -> np.ndarray:
    """P(a < b) (``inclusive``: a <= b) of independent Normals or numbers (std 0)."""
    def moments(x: Any) -> tuple[Any, Any]:
        if isinstance(x, Normal):
            return x.mean, x.std
        if isinstance(x, DISTRIBUTIONS):
            raise ResinEvaluationError(Diagnostic("an atom-vs-atom comparison takes Normal values", code="semiring",
                                                  hint="give both sides as Normal(mean, std) or numbers"))
        return x, 0.0

    (ma, sa), (mb, sb) = moments(a), moments(b)
    return _below(Normal(np.subtract(ma, mb), np.sqrt(np.square(sa) + np.square(sb))), 0.0, inclusive)


def value_weights(var: Variable, env: Mapping[str, Any], n: int) -> np.ndarray:
    """``[arity, n]`` P(variable = value) per point (intervals: masses between consecutive cuts)."""
    if var.role == "clause":
        p = float(var.probability)  # type: ignore[arg-type]
        return np.repeat(np.array([[1.0 - p], [p]]), n, axis=1)
    value = env[var.key]
    if var.role == "interval":
        cum = [np.zeros(n)] + [np.broadcast_to(_below(value, t, inc), (n,)) for t, inc in var.cuts] + [np.ones(n)]
        return np.maximum(np.diff(np.stack(cum), axis=0), 0.0)
    if var.role in ("boolean", "context"):
        p = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
        return np.stack([1.0 - p, p])
    if var.role == "categorical":
        return np.stack([np.broadcast_to(np.asarray(env[c], dtype=np.float64), (n,)) for c in var.categories])
    if var.role == "pair":
        a, b = env[var.key], env[var.other]
        cum = [np.zeros(n), np.broadcast_to(_pair_below(a, b, False), (n,)),
               np.broadcast_to(_pair_below(a, b, True), (n,)), np.ones(n)]
        return np.maximum(np.diff(np.stack(cum), axis=0), 0.0)
    raise ResinEvaluationError(Diagnostic(f"no explanation semantics for variables of role '{var.role}'",
                                          code="semiring", hint="explanations cover boolean, numeric and clause "
                                                                "variables"))


def describe_value(program: CompiledProgram, var: Variable, value: int) -> str:
    """Readable text of ``var = value``: ``over(crossing)``, ``not is_bus``, ``distance(crossing) in [5, 10)``,
    ``clause 12 (lucky <- P(0.8) ...) fired``."""
    if value < 0:
        return f"{var.key} = ?"
    if var.role in ("boolean", "context"):
        return var.key if value else f"not {var.key}"
    if var.role == "categorical":
        return var.categories[value]
    if var.role == "clause":
        index = int(var.key[len("__pc("):-1].split(",")[0])
        clause = program.checked.program.clauses[index]
        where = f"line {clause.span.line}" if clause.span.line else f"clause {index}"
        args = var.key[len("__pc("):-1].split(",")[1:]
        ground = f" with {', '.join(args)}" if args else ""
        return f"P({clause.probability or 0.0:g}) clause for {clause.head.key} ({where}){ground} " + \
            ("fired" if value else "did not fire")
    label = value_label(var, value)  # the diagram drawing's interval text: '< 5', '[5, 10)', '= 3', '>= 10'
    if label == "any":
        return f"{var.key} any value"
    return f"{var.key} {label}" if label[0] in "<>=" else f"{var.key} in {label}"
