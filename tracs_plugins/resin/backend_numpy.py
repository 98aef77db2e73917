"""NumPy backend: executes a :class:`Tape` on one chunk of flat arrays with ``out=`` buffers.

Chunks (default 2**15 points) keep every register in cache; the caller runs chunks on
a thread pool (NumPy and SciPy ufuncs release the GIL), so one evaluation uses all cores.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import ndtr

from tracs_plugins.sources import Normal

from .circuit import Tape

__all__ = ["run_tape"]

_BINARY = {"add": np.add, "sub": np.subtract, "mul": np.multiply}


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
            if ins.op == "cum":
                _, key, threshold, inclusive = ins.leaf  # type: ignore[misc]
                value = env[key]
                if isinstance(value, Normal):
                    # P(x < t) = P(x <= t) = Phi((t - mean) / std); std == 0 is a point mass whose
                    # 0/0 at x == t becomes NaN: fmax/fmin resolve it to the strict/inclusive step.
                    np.subtract(threshold, value.mean, out=out)
                    np.divide(out, value.std, out=out)
                    ndtr(out, out=out)
                    (np.fmin(out, 1.0, out=out) if inclusive else np.fmax(out, 0.0, out=out))
                else:
                    (np.less_equal if inclusive else np.less)(value, threshold, out=out)
            else:
                _BINARY[ins.op](slots[ins.a], slots[ins.b], out=out)
    return [slots[o] for o in tape.outputs]
