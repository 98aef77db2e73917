"""Torch entry point of the evaluator: tensors in, a tensor out, same device, differentiable."""

from __future__ import annotations

from typing import Any

import torch

from tracs_plugins.sources import DISTRIBUTIONS, Exponential, LogNormal, Normal, Uniform
from tracs_plugins.vocabulary import SourceKind

from .backend_torch import run_tape
from .errors import Diagnostic, ResinEvaluationError

__all__ = ["evaluate_torch"]


def evaluate_torch(evaluator, target: str, values: dict[str, Any], validate: bool, chunk_size: int,
                   threads: int | None) -> torch.Tensor:
    """Tensors in, tensor out. CPU tensors that need no gradient take the chunked NumPy path
    on the same memory (zero-copy both ways), which is faster on CPU than whole-tensor ops."""
    leaves = [x for v in values.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
    tensors = [x for x in leaves if isinstance(x, torch.Tensor)]
    device = tensors[0].device
    if all(t.device.type == "cpu" and not t.requires_grad for t in tensors) and (
            torch.is_grad_enabled() is False or not any(t.requires_grad for t in tensors)):
        as_np = {k: type(v)(*(_np(x) for x in v)) if isinstance(v, DISTRIBUTIONS) else _np(v) for k, v in values.items()}
        return torch.from_numpy(evaluator.evaluate_numpy(target, as_np, validate, chunk_size, threads))
    floats = [x.dtype for x in tensors if x.is_floating_point()]
    dtype = torch.float64 if torch.float64 in floats else (floats[0] if floats else torch.get_default_dtype())

    def conv(x: Any, numeric: bool) -> torch.Tensor:
        t = torch.as_tensor(x, device=device)
        if t.is_floating_point() or not numeric:
            t = t.to(dtype)
        return t

    env: dict[str, Any] = {}
    for key, v in values.items():
        kind = evaluator.diagram.sources[key]
        if isinstance(v, DISTRIBUTIONS):
            env[key] = type(v)(*(conv(x, True) for x in v))
        else:
            env[key] = conv(v, kind is SourceKind.NUMBER)
    flat = [x for v in env.values() for x in (v if isinstance(v, DISTRIBUTIONS) else (v,))]
    try:
        shape = torch.broadcast_shapes(*(x.shape for x in flat))
    except RuntimeError as exc:
        raise ResinEvaluationError(Diagnostic("source tensors do not broadcast to one shape", code="shape",
                                              path=evaluator.path, hint="give every atom the same shape")) from exc
    if validate:
        _validate(evaluator, env)
    ctx_keys = [evaluator.diagram.variables[v].key for v in evaluator.context[target]]
    codes, present = _codes(env, ctx_keys, shape)
    tape = evaluator.plan(target, present)
    results = run_tape(tape, env, dtype)
    results = [r if isinstance(r, torch.Tensor) else torch.tensor(r, dtype=dtype, device=device) for r in results]
    if len(present) == 1:
        return torch.broadcast_to(results[0], shape)
    out = torch.broadcast_to(results[0], shape)
    for code, value in zip(present[1:], results[1:], strict=True):
        out = torch.where(codes == code, value, out)
    return out


def _np(x: Any) -> Any:
    return x.detach().numpy() if isinstance(x, torch.Tensor) else x


def _codes(env: dict[str, Any], ctx_keys: list[str], shape) -> tuple[Any, tuple[int, ...]]:
    if not ctx_keys:
        return None, (-1,)
    values = [env[k].detach() for k in ctx_keys]
    deterministic = all(bool(torch.all((v == 0) | (v == 1))) for v in values)
    if not deterministic:
        return None, (-1,)
    codes = torch.zeros(shape, dtype=torch.int64, device=values[0].device)
    for i, v in enumerate(values):
        codes = codes + (v == 1).to(torch.int64) * (1 << i)
    counts = torch.bincount(codes.reshape(-1), minlength=1 << len(ctx_keys))
    present = tuple(int(c) for c in torch.nonzero(counts).reshape(-1).tolist())
    return codes, present


def _distribution_problem(value: Any) -> str | None:
    def finite(x: torch.Tensor) -> bool:
        return bool(torch.all(torch.isfinite(x)))

    if isinstance(value, Normal):
        if not finite(value.mean) or not bool(torch.all(value.std >= 0)):
            return "Normal parameters must be finite with std >= 0"
    elif isinstance(value, LogNormal):
        if not finite(value.mu) or not bool(torch.all(value.sigma >= 0)):
            return "LogNormal parameters must be finite with sigma >= 0"
    elif isinstance(value, Exponential):
        if not finite(value.rate) or not bool(torch.all(value.rate > 0)):
            return "Exponential rates must be finite and > 0"
    elif isinstance(value, Uniform):
        if not finite(value.low) or not finite(value.high) or not bool(torch.all(value.high >= value.low)):
            return "Uniform bounds must be finite with low <= high"
    return None


def _validate(evaluator, env: dict[str, Any]) -> None:
    for key, value in env.items():
        kind = evaluator.diagram.sources[key]
        bad = None
        if kind is SourceKind.DENSITY:
            bad = _distribution_problem(value)
        elif kind is SourceKind.NUMBER:
            if value.is_floating_point() and bool(torch.any(torch.isnan(value))):
                bad = "numbers must not be NaN"
        elif not bool(torch.all((value >= 0) & (value <= 1))):
            bad = "probabilities must lie in [0, 1]"
        if bad:
            raise ResinEvaluationError(Diagnostic(f"invalid values for atom '{key}': {bad}", path=evaluator.path,
                                                  code="invalid-values",
                                                  hint="check the StaR Map output for this atom, or pass validate=False"))
    for categories in evaluator.categorical_groups(env):
        total = sum(env[c].detach().to(torch.float64) for c in categories)
        evaluator.check_categorical_sum(categories, float(torch.max(torch.abs(total - 1.0))) if total.numel() else 0.0)
