"""Compiled distance of each state to the nearest sampled disc of the other agents at its step.

What ``distance`` and ``approaches`` to an agent class need (:mod:`.agent_probe`): the agents
are pruned per step by lower and upper distance bounds, then measured sample by sample,
without the ``[A, K, T, N]`` arrays of the NumPy form.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["agent_min_distance"]


@numba.njit(cache=True, nogil=True)
def agent_min_distance(
    states: np.ndarray,
    mu: np.ndarray,
    std: np.ndarray,
    z: np.ndarray,
    valid: np.ndarray,
    radius: float,
    absent: float,
) -> np.ndarray:
    """``[K, T, N]`` distance of state (k, t) to the nearest disc among the agents' n-th samples at step t.

    Agent a's n-th sample at step t is ``mu[a, t] + std[a, t] * z[a, n]`` (``states [K, T, 2]``,
    ``mu [A, T, 2]``, ``std [A, T]``, ``z [A, N, 2]``, ``valid [A, T]``); discs of ``radius``,
    0 inside, ``absent`` where no agent is valid at step t. Per step, only agents whose lower
    bound ``|mu - g| - rho - spread`` (g, rho: the ball of the K states; spread: the agent's
    largest sample displacement) beats the best upper bound are measured: the same pruning as
    :attr:`agent_probe.AgentProbe._nearest`, and the same operations per sample as its NumPy path.
    """
    k_modes, t_steps = states.shape[0], states.shape[1]
    a_count, n = z.shape[0], z.shape[1]
    out = np.empty((k_modes, t_steps, n))
    zmax = np.zeros(a_count)
    for a in range(a_count):
        for s in range(n):
            zmax[a] = max(zmax[a], math.sqrt(z[a, s, 0] * z[a, s, 0] + z[a, s, 1] * z[a, s, 1]))
    dg = np.empty(a_count)
    spread = np.empty(a_count)
    cx = np.empty((a_count, n))
    cy = np.empty((a_count, n))
    best = np.empty(n)
    for t in range(t_steps):
        gx = 0.0
        gy = 0.0
        for k in range(k_modes):
            gx += states[k, t, 0]
            gy += states[k, t, 1]
        gx /= k_modes
        gy /= k_modes
        rho = 0.0
        for k in range(k_modes):
            rho = max(rho, math.sqrt((states[k, t, 0] - gx) ** 2 + (states[k, t, 1] - gy) ** 2))
        upper = np.inf
        for a in range(a_count):
            if valid[a, t]:
                dg[a] = math.sqrt((mu[a, t, 0] - gx) ** 2 + (mu[a, t, 1] - gy) ** 2)
                spread[a] = std[a, t] * zmax[a]
                upper = min(upper, dg[a] + rho + spread[a])
        upper += 1e-9 * (1.0 + upper)  # rounding: the bound stays conservative
        kept = 0
        for a in range(a_count):
            if valid[a, t] and dg[a] - rho - spread[a] <= upper:
                for s in range(n):  # the samples' centres, as the NumPy path forms them
                    cx[kept, s] = mu[a, t, 0] + std[a, t] * z[a, s, 0]
                    cy[kept, s] = mu[a, t, 1] + std[a, t] * z[a, s, 1]
                kept += 1
        for k in range(k_modes):
            if kept == 0:
                out[k, t, :] = absent
                continue
            px = states[k, t, 0]
            py = states[k, t, 1]
            best[:] = np.inf
            for q in range(kept):
                for s in range(n):
                    dx = px - cx[q, s]
                    dy = py - cy[q, s]
                    d2 = dx * dx + dy * dy
                    if d2 < best[s]:
                        best[s] = d2
            for s in range(n):
                out[k, t, s] = max(math.sqrt(best[s]) - radius, 0.0)
    return out
