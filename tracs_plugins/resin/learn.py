"""Learning clause weights: fit every ``P(p)`` of a program by batched gradient descent.

The paper leaves the rule probabilities hand-set ("not learned from data", Limitations);
pyresin's ProbGradient fits them one point at a time. Here the whole data set is one
batch through the torch evaluator (``CompiledProgram.evaluate(..., parameters=)``), and
each weight is a logit, ``p = sigmoid(theta)``, so it stays in (0, 1) without clipping.

:func:`fit_weights` is the optimiser (L-BFGS with a strong-Wolfe line search, or Adam)
over any objective of the weights; :func:`learn_from_table` is maximum likelihood of an
observed 0/1 (or soft) target given the source values (Bernoulli log-likelihood), and
``tracs_plugins.rules.trajectories`` ranks ground-truth futures first. Torch is imported only here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracs_plugins.sources import Normal

from .errors import Diagnostic, ResinError
from .evaluator_inputs import torch_intra_op_threads
from .program import CompiledProgram

__all__ = ["FitResult", "ResinLearnError", "fit_weights", "learn_from_table", "table_nll", "resolve_fixed"]

#: Probabilities are kept inside [EPS, 1 - EPS] before a log, so one impossible label is a large
#: finite loss rather than inf (and L-BFGS's line search stays finite).
EPS = 1e-12
#: Starting weights are the written ones, moved this far inside (0, 1) (a logit of 0 or 1 is infinite).
INIT_MARGIN = 0.02


class ResinLearnError(ResinError):
    """Bad learning input: a table column, a fixed parameter name, an empty data set."""


@dataclass
class FitResult:
    """Fitted weights (every parameter of the program, the fixed ones at their value)."""

    parameters: dict[str, float]
    initial: dict[str, float]
    fixed: dict[str, float]
    loss: float
    initial_loss: float
    steps: int
    converged: bool
    optimizer: str = "lbfgs"  # Adam has no stopping rule: ``converged`` stays False
    std_error: dict[str, float] = field(default_factory=dict)  # from the observed information, if computed
    unused: list[str] = field(default_factory=list)  # weights the data carry no gradient for


Progress = Callable[[int, float], None]


def resolve_fixed(program: CompiledProgram, fixed: Iterable[str]) -> dict[str, float]:
    """``['h#0', 'g#1=0.7']`` -> name -> value (the written value unless ``=VALUE`` is given)."""
    params = program.parameters
    out: dict[str, float] = {}
    for item in fixed:
        name, _, raw = item.partition("=")
        name = name.strip()
        if name not in params:
            raise ResinLearnError(Diagnostic(
                f"--fix {item}: the program has no clause parameter '{name}'", path=program.path,
                code="unknown-parameter", hint="parameters are " + (", ".join(params) or "none")))
        try:
            value = float(raw) if raw else params[name]
        except ValueError:
            raise ResinLearnError(Diagnostic(f"--fix {item}: '{raw}' is not a number", path=program.path,
                                             code="bad-value", hint="write --fix NAME or --fix NAME=0.8")) from None
        if not 0.0 <= value <= 1.0:
            raise ResinLearnError(Diagnostic(f"--fix {item}: {value:g} is outside [0, 1]", path=program.path,
                                             code="bad-value", hint="a clause weight is a probability"))
        out[name] = value
    if not set(params) - set(out):
        raise _nothing_to_learn(program)
    return out


def _nothing_to_learn(program: CompiledProgram) -> ResinLearnError:
    return ResinLearnError(Diagnostic("nothing to learn: the program has no free P(...) clause weight",
                                      path=program.path, code="no-parameters",
                                      hint="write weighted clauses as 'h <- P(0.8) if body.' or drop --fix"))


def fit_weights(program: CompiledProgram, objective: Callable[[dict[str, Any]], Any], *,
                fixed: Mapping[str, float] | None = None, initial: Mapping[str, float] | None = None,
                optimizer: str = "lbfgs", steps: int = 100, lr: float | None = None, tolerance: float = 1e-10,
                progress: Progress | None = None, std_errors: bool = False,
                torch_threads: int | None = 1) -> FitResult:
    """Minimise ``objective(parameters)`` over the program's free clause weights.

    ``objective`` gets name -> 0-dim float64 tensor for EVERY parameter (fixed ones as
    constants) and returns a scalar tensor. L-BFGS (default) runs ``steps`` outer steps of
    up to 20 iterations each and stops when the loss changes by less than ``tolerance``;
    Adam runs ``steps`` steps at ``lr`` (default 0.05). ``std_errors`` adds the standard
    error of each free weight from the inverse Hessian of ``objective`` in probability space
    (meaningful when ``objective`` is a summed negative log-likelihood). ``torch_threads``:
    torch's intra-op threads during the fit (restored after; None leaves them): one by
    default, as the NumPy evaluator does, because torch's OpenMP team on a shared CPU
    spun instead of working (measured on 2 loaded cores: 1.7 ms per gradient of 20,000
    rows with 1 thread, 19 ms with 2).
    """
    if torch_threads is None:
        return _fit(program, objective, fixed, initial, optimizer, steps, lr, tolerance, progress, std_errors)
    with torch_intra_op_threads(torch_threads):
        return _fit(program, objective, fixed, initial, optimizer, steps, lr, tolerance, progress, std_errors)


def _fit(program: CompiledProgram, objective: Callable[[dict[str, Any]], Any], fixed: Mapping[str, float] | None,
         initial: Mapping[str, float] | None, optimizer: str, steps: int, lr: float | None, tolerance: float,
         progress: Progress | None, std_errors: bool) -> FitResult:
    import torch

    written = program.parameters
    fixed = dict(fixed or {})
    start = {n: float(np.clip((initial or {}).get(n, p), INIT_MARGIN, 1 - INIT_MARGIN)) for n, p in written.items()}
    free = [n for n in written if n not in fixed]
    if not free:
        raise _nothing_to_learn(program)
    theta = torch.tensor([math.log(start[n] / (1 - start[n])) for n in free], dtype=torch.float64,
                         requires_grad=True)
    constants = {n: torch.tensor(v, dtype=torch.float64) for n, v in fixed.items()}

    def weights(t: Any) -> dict[str, Any]:
        probs = torch.sigmoid(t)
        values = dict(constants)
        values.update({n: probs[i] for i, n in enumerate(free)})
        return values

    with torch.no_grad():
        initial_loss = float(objective(weights(theta)))
    if not math.isfinite(initial_loss):
        raise ResinLearnError(Diagnostic(f"the loss at the starting weights is {initial_loss}", path=program.path,
                                         code="bad-loss", hint="check the data for NaN or infinite values"))
    if optimizer == "lbfgs":
        opt = torch.optim.LBFGS([theta], lr=1.0 if lr is None else lr, max_iter=20, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=tolerance * 1e-2, history_size=20)
    elif optimizer == "adam":
        opt = torch.optim.Adam([theta], lr=0.05 if lr is None else lr)
    else:
        raise ResinLearnError(Diagnostic(f"unknown optimizer '{optimizer}'", code="bad-option",
                                         hint="use lbfgs or adam"))

    def closure() -> Any:
        opt.zero_grad()
        loss = objective(weights(theta))
        loss.backward()
        return loss

    previous, loss_value, converged, step = initial_loss, initial_loss, False, 0
    gradient_seen = torch.zeros(len(free), dtype=torch.bool)
    for step in range(1, steps + 1):  # noqa: B007 - the count is reported
        opt.step(closure)
        with torch.no_grad():  # L-BFGS's step returns the loss before its iterations: measure after
            loss_value = float(objective(weights(theta)))
        if theta.grad is not None:
            gradient_seen |= theta.grad.detach() != 0
        if not all(math.isfinite(x) for x in theta.detach().tolist()):
            raise ResinLearnError(Diagnostic("the fit diverged (a weight's logit is not finite)", path=program.path,
                                             code="diverged", hint="try --optimizer adam with a smaller --lr"))
        if progress is not None:
            progress(step, loss_value)
        if optimizer == "lbfgs" and abs(previous - loss_value) <= tolerance * max(1.0, abs(previous)):
            converged = True
            break
        previous = loss_value
    with torch.no_grad():
        final = weights(theta)
        loss_value = float(objective(final))
    fitted = {n: float(final[n]) for n in written}
    result = FitResult(fitted, {n: written[n] for n in written}, fixed, loss_value, initial_loss, step, converged,
                       optimizer, unused=[n for i, n in enumerate(free) if not bool(gradient_seen[i])])
    if std_errors:
        result.std_error = _std_errors(objective, free, fitted, constants)
    return result


def _std_errors(objective: Callable[[dict[str, Any]], Any], free: list[str], fitted: dict[str, float],
                constants: dict[str, Any]) -> dict[str, float]:
    """sqrt(diag(H^-1)) of the objective in probability space (the observed information)."""
    import torch

    p0 = torch.tensor([fitted[n] for n in free], dtype=torch.float64)

    def f(p: Any) -> Any:
        return objective(dict(constants) | {n: p[i] for i, n in enumerate(free)})

    hessian = torch.autograd.functional.hessian(f, p0)
    try:
        cov = torch.linalg.inv(hessian)
    except RuntimeError:  # singular: some weight is not identified by the data
        return {n: math.inf for n in free}
    return {n: math.sqrt(v) if v > 0 else math.inf for n, v in zip(free, torch.diagonal(cov).tolist(), strict=True)}


def _as_tensors(sources: Mapping[str, Any]) -> dict[str, Any]:
    import torch

    def t(x: Any) -> Any:
        return torch.as_tensor(np.asarray(x, dtype=np.float64))

    return {k: Normal(t(v.mean), t(v.std)) if isinstance(v, Normal) else t(v) for k, v in sources.items()}


def table_nll(program: CompiledProgram, sources: Mapping[str, Any], labels: Any,
              target: str | None = None) -> Callable[[dict[str, Any]], Any]:
    """The summed Bernoulli negative log-likelihood of ``labels`` (0/1 or soft) as an objective.

    Sources are checked once (ranges, forms) and then evaluated without checks at every step.
    """
    import torch

    program.evaluate(sources, target)  # every check, with the written weights: errors name the atom
    env = _as_tensors(sources)
    y = torch.as_tensor(np.asarray(labels, dtype=np.float64))

    def objective(parameters: dict[str, Any]) -> Any:
        p = program.evaluate(env, target, parameters=parameters, validate=False).clamp(EPS, 1 - EPS)
        return -(y * torch.log(p) + (1 - y) * torch.log1p(-p)).sum()

    return objective


def learn_from_table(program: CompiledProgram, sources: Mapping[str, Any], labels: Any, *,
                     target: str | None = None, fixed: Mapping[str, float] | None = None,
                     **options: Any) -> FitResult:
    """Maximum-likelihood clause weights for observed target values.

    ``sources`` maps each atom the target needs to one value per row (arrays, ``Normal``
    for Density atoms), ``labels`` the observed target per row (0/1, or a probability).
    ``loss`` in the result is the mean negative log-likelihood per row. Options go to
    :func:`fit_weights` (``optimizer``, ``steps``, ``lr``, ``progress``).
    """
    n = int(np.size(labels))
    if n == 0:
        raise ResinLearnError(Diagnostic("no rows to learn from", path=program.path, code="empty",
                                         hint="give at least one labelled row"))
    objective = table_nll(program, sources, labels, target)
    options.setdefault("std_errors", True)
    result = fit_weights(program, objective, fixed=fixed, **options)
    result.loss /= n
    result.initial_loss /= n
    return result
