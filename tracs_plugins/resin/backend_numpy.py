"""NumPy backend: executes a :class:`Tape` on one chunk of flat arrays with ``out=`` buffers.

Chunks (default 2**16 points, measured best here) keep the registers near the cache; the
caller runs chunks on a thread pool (NumPy and SciPy ufuncs release the GIL), so one
evaluation uses all cores.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import ndtr

from tracs_plugins.sources import Normal, is_distribution

from .circuit import Tape

__all__ = ["run_tape"]

_BINARY = {"add": np.add, "sub": np.subtract, "mul": np.multiply}


_SQRT1_2 = 0.7071067811865476


def _normal_cdf(out: np.ndarray, mean: Any, std: Any, threshold: float) -> None:
    """``out = Phi((threshold - mean) / std)``.

    SciPy's ndtr is scalar code (~10 ns/point). When torch is already imported, its
    vectorised ``erfc`` runs on the same memory instead (zero-copy, ~1 ns/point) via
    Phi(z) = erfc(-z / sqrt 2) / 2; both are accurate to ~1e-16 absolute. Torch is
    never imported here, so the CLI stays light.
    """
    torch = sys.modules.get("torch")
    if torch is not None and out.flags.c_contiguous and out.dtype in (np.float32, np.float64):
        np.subtract(mean, threshold, out=out)
        np.divide(out, std, out=out)
        np.multiply(out, _SQRT1_2, out=out)
        t = torch.from_numpy(out)
        torch.erfc(t, out=t)
        np.multiply(out, 0.5, out=out)
    else:
        np.subtract(threshold, mean, out=out)
        np.divide(out, std, out=out)
        ndtr(out, out=out)


def refuse_non_normal(value: Any, key: str) -> None:
    """An atom-vs-atom comparison has its closed form for Normals (and numbers) only."""
    if is_distribution(value) and not isinstance(value, Normal):
        from .errors import ResinEvaluationError

        raise ResinEvaluationError(f"atom '{key}' is compared with another atom: give it as Normal(mean, std) "
                                   f"(the closed form P(X < Y) is for Normals), not {type(value).__name__}",
                                   code="wrong-source-form")


def _moments(value: Any, key: str) -> tuple[Any, Any]:
    """(mean, std) of one side of an atom-vs-atom comparison: a Normal, or a number (std 0)."""
    if isinstance(value, Normal):
        return value.mean, value.std
    refuse_non_normal(value, key)
    return value, 0.0


def run_tape(tape: Tape, env: Mapping[str, Any], registers: Sequence[np.ndarray], n: int) -> list[Any]:
    """Run ``tape`` for ``n`` points; ``env`` maps atom keys to chunk arrays (or scalars / Normal).

    Returns the output values (arrays of length ``n`` that may alias ``registers``, or scalars).
    """
    slots: list[Any] = [r[:n] for r in registers[:tape.n_registers]]
    slots.extend(env[key] for key in tape.inputs)
    slots.extend(tape.constants)
    with np.errstate(divide="ignore", invalid="ignore"):
        for ins in tape.code:
            out = slots[ins.out]
            if ins.op == "pair":
                _, key, other, inclusive = ins.leaf  # type: ignore[misc]
                (ma, sa), (mb, sb) = _moments(env[key], key), _moments(env[other], other)
                # P(a < b) = P(a - b < 0) for independent Normals (a Number is a point mass)
                _normal_cdf(out, np.subtract(ma, mb), np.sqrt(np.square(sa) + np.square(sb)), 0.0)
                (np.fmin(out, 1.0, out=out) if inclusive else np.fmax(out, 0.0, out=out))
            elif ins.op == "cum":
                _, key, threshold, inclusive = ins.leaf  # type: ignore[misc]
                value = env[key]
                if is_distribution(value) and not isinstance(value, Normal):
                    out[...] = value.cdf(threshold, inclusive)
                elif isinstance(value, Normal):
                    # P(x < t) = P(x <= t) = Phi((t - mean) / std); std == 0 is a point mass whose
                    # 0/0 at x == t becomes NaN: fmax/fmin resolve it to the strict/inclusive step.
                    _normal_cdf(out, value.mean, value.std, threshold)
                    (np.fmin(out, 1.0, out=out) if inclusive else np.fmax(out, 0.0, out=out))
                else:
                    (np.less_equal if inclusive else np.less)(value, threshold, out=out)
            else:
                _BINARY[ins.op](slots[ins.a], slots[ins.b], out=out)
    return [slots[o] for o in tape.outputs]
