"""The trust head's inputs: the 43 hand-crafted scalars of the paper's Table 3 plus latents.

Every feature is a function of the backbone scores ``p_bb[B, K]``, the TraCS scores
``p_tr[B, K]``, the candidate endpoints and the focal class, computed for all
scenarios at once with tensor ops (no Python loop over scenarios). The order is
fixed and named by :data:`TRUST_FEATURE_NAMES`, so the network can split its input
by index and a checkpoint can refuse features of another layout.

Choices the paper leaves open (see ``docs/trust.md``):

- entropies and KL divergences are in bits (Table 3 says bits for the entropies; we
  use the same base for the KLs so the entropy difference and KLs share one unit);
- probabilities are clamped at :data:`PROB_FLOOR` inside logarithms so a zero score
  gives a large finite KL instead of ``inf``;
- Spearman's rho uses average ranks for ties and is 0 when either vector is constant
  (e.g. uniform TraCS scores: no ranking information);
- ranks are 1-based competition ranks: 1 + the number of candidates scored strictly
  higher; argmax ties go to the lowest candidate index;
- endpoint displacement is ``||tau_k(T) - origin||_2``, with ``origin`` the focal
  agent's last observed position; the std across candidates is the population std.
"""

from __future__ import annotations

import math

import torch

from tracs_plugins.errors import TracsError
from tracs_plugins.vocabulary import AGENT_CLASSES

__all__ = [
    "NUM_MODES",
    "PROB_FLOOR",
    "RANK_DTYPE",
    "TRUST_FEATURE_NAMES",
    "TrustInputError",
    "trust_feature_names",
    "trust_features",
    "trust_latents",
    "tie_aware_argmax",
    "average_ranks",
    "spearman",
    "focal_origins",
]

#: AV2 asks for K = 6 candidates; Table 3's 43 features assume it.
NUM_MODES = 6
#: Floor for probabilities inside logarithms (entropy, KL).
PROB_FLOOR = 1e-12
#: The precision the rank features (argmax, competition ranks, Spearman's ranks) compare probabilities in.
#: A gate is fitted on a prediction cache, which stores the probabilities in float32, and applied by the
#: callback to the same numbers in float64. Ranked in float64, modes tied in float32 (TraCS scores cluster)
#: break their tie by rounding noise, and the gate sees other features at test time than it was fitted on
#: (measured on QCNet: 8 of 400 gate decisions flipped). Both paths round the same float64 values, so in
#: float32 they rank alike.
RANK_DTYPE = torch.float32


class TrustInputError(TracsError, ValueError):
    """Inputs the trust head cannot use; the message names the field and the fix."""


def trust_feature_names(num_modes: int = NUM_MODES) -> tuple[str, ...]:
    """Names of the hand-crafted features, in the order :func:`trust_features` emits them.

    ``4 * num_modes + 19`` names: 43 for the paper's K = 6.
    """
    k = range(1, num_modes + 1)
    names: list[str] = []
    names += [f"bb_score_{i}" for i in k]
    names += [f"bb_sorted_{i}" for i in k]
    names += ["bb_entropy_bits"]
    names += [f"tr_score_{i}" for i in k]
    names += [f"tr_sorted_{i}" for i in k]
    names += ["tr_entropy_bits"]
    names += ["spearman_bb_tr"]
    names += ["kl_bb_tr_bits", "kl_tr_bb_bits"]
    names += ["entropy_diff_tr_minus_bb"]
    names += ["margin_top2_bb", "margin_top2_tr"]
    names += ["tr_score_at_bb_argmax", "bb_score_at_tr_argmax"]
    names += ["tr_rank_of_bb_argmax", "bb_rank_of_tr_argmax"]
    names += ["endpoint_disp_mean", "endpoint_disp_std"]
    names += [f"class_{c}" for c in AGENT_CLASSES]
    return tuple(names)


#: The paper's 43 feature names (K = 6), in their fixed order.
TRUST_FEATURE_NAMES: tuple[str, ...] = trust_feature_names(NUM_MODES)


def _entropy_bits(p: torch.Tensor) -> torch.Tensor:
    """Shannon entropy in bits along the last axis; 0 log 0 = 0."""
    logp = torch.log2(p.clamp_min(PROB_FLOOR))
    return -(torch.where(p > 0, p * logp, torch.zeros_like(p))).sum(-1)


def _kl_bits(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) in bits along the last axis; terms with p = 0 vanish."""
    ratio = torch.log2(p.clamp_min(PROB_FLOOR)) - torch.log2(q.clamp_min(PROB_FLOOR))
    return torch.where(p > 0, p * ratio, torch.zeros_like(p)).sum(-1)


def tie_aware_argmax(x: torch.Tensor) -> torch.Tensor:
    """The first index of the row's maximum, compared in :data:`RANK_DTYPE` (a cached and a live copy of the
    same scores pick the same mode)."""
    return x.to(RANK_DTYPE).argmax(-1)


def average_ranks(x: torch.Tensor) -> torch.Tensor:
    """1-based ascending ranks along the last axis, ties (in :data:`RANK_DTYPE`) sharing their average rank."""
    r = x.to(RANK_DTYPE)
    less = (r.unsqueeze(-1) > r.unsqueeze(-2)).sum(-1).to(x.dtype)  # #{j: x_j < x_i}
    equal = (r.unsqueeze(-1) == r.unsqueeze(-2)).sum(-1).to(x.dtype)  # includes i itself
    return less + (equal + 1.0) / 2.0


def spearman(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Spearman's rho along the last axis (Pearson of average ranks); 0 if either is constant."""
    ra = average_ranks(a)
    rb = average_ranks(b)
    ra = ra - ra.mean(-1, keepdim=True)
    rb = rb - rb.mean(-1, keepdim=True)
    denom = torch.sqrt((ra * ra).sum(-1) * (rb * rb).sum(-1))
    num = (ra * rb).sum(-1)
    safe = denom > 0
    return torch.where(safe, num / torch.where(safe, denom, torch.ones_like(denom)), torch.zeros_like(num))


def _competition_rank(scores: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """1 + number of candidates scored strictly higher than candidate ``index`` (per row, in :data:`RANK_DTYPE`)."""
    r = scores.to(RANK_DTYPE)
    at = r.gather(-1, index.unsqueeze(-1))
    return 1.0 + (r > at).sum(-1).to(scores.dtype)


def _check_probabilities(name: str, p: torch.Tensor, shape: tuple[int, ...] | None = None) -> None:
    if p.ndim != 2:
        raise TrustInputError(f"Expected `{name}` of shape [B, K] but got {tuple(p.shape)}")
    if shape is not None and tuple(p.shape) != shape:
        raise TrustInputError(f"Expected `{name}` of shape {list(shape)} but got {list(p.shape)}")
    if not torch.isfinite(p).all():
        raise TrustInputError(f"`{name}` holds NaN or inf values; fix the scores that produced them")
    if (p < 0).any():
        raise TrustInputError(f"`{name}` holds negative probabilities (min {float(p.min()):.3g})")


def trust_features(
    p_backbone: torch.Tensor,
    p_tracs: torch.Tensor,
    trajectories: torch.Tensor,
    agent_class: torch.Tensor,
    origin: torch.Tensor | None = None,
) -> torch.Tensor:
    """The hand-crafted trust features of Table 3 for a batch of scenarios.

    Args:
        p_backbone: ``[B, K]`` backbone mode probabilities.
        p_tracs: ``[B, K]`` TraCS trajectory scores (eq. 3, normalised).
        trajectories: ``[B, K, T, 2]`` candidates in the global frame (metres).
        agent_class: ``[B]`` index into :data:`AGENT_CLASSES`.
        origin: ``[B, 2]`` the focal agent's last observed position (see
            :func:`focal_origins`). If None, each candidate's first predicted point is
            used instead (its displacement over the horizon minus one step); pass the
            same choice at training and at inference time.

    Returns:
        ``[B, 4K + 19]`` float tensor (``[B, 43]`` for K = 6) in the order of
        :func:`trust_feature_names`, on the inputs' device.

    Example:
        >>> p = torch.full((2, 6), 1 / 6)
        >>> traj = torch.zeros(2, 6, 60, 2)
        >>> trust_features(p, p, traj, torch.tensor([0, 4])).shape
        torch.Size([2, 43])
    """
    if trajectories.ndim != 4 or trajectories.shape[-1] != 2:
        raise TrustInputError(f"Expected `trajectories` of shape [B, K, T, 2] but got {tuple(trajectories.shape)}")
    b, k = trajectories.shape[:2]
    dtype = torch.promote_types(p_backbone.dtype, torch.float32)
    p_bb = p_backbone.to(dtype)
    p_tr = p_tracs.to(device=p_bb.device, dtype=dtype)
    _check_probabilities("p_backbone", p_bb, (b, k))
    _check_probabilities("p_tracs", p_tr, (b, k))
    agent_class = agent_class.to(p_bb.device).long().reshape(-1)
    if agent_class.shape[0] != b:
        raise TrustInputError(f"Expected `agent_class` of shape [{b}] but got {list(agent_class.shape)}")
    bad = (agent_class < 0) | (agent_class >= len(AGENT_CLASSES))
    if bad.any():
        raise TrustInputError(
            f"`agent_class` must index {list(AGENT_CLASSES)} (0..{len(AGENT_CLASSES) - 1}); "
            f"got {sorted(set(agent_class[bad].tolist()))} at rows {bad.nonzero().flatten()[:5].tolist()}"
        )

    h_bb = _entropy_bits(p_bb)
    h_tr = _entropy_bits(p_tr)
    sorted_bb = p_bb.sort(-1, descending=True).values
    sorted_tr = p_tr.sort(-1, descending=True).values
    top_bb = tie_aware_argmax(p_bb)
    top_tr = tie_aware_argmax(p_tr)
    margin = (lambda s: s[:, 0] - s[:, 1]) if k > 1 else (lambda s: torch.zeros_like(s[:, 0]))

    traj = trajectories.to(device=p_bb.device, dtype=dtype)
    end = traj[:, :, -1, :]
    if origin is None:
        start = traj[:, :, 0, :]
    else:
        origin = origin.to(device=p_bb.device, dtype=dtype)
        if tuple(origin.shape) != (b, 2):
            raise TrustInputError(f"Expected `origin` of shape [{b}, 2] but got {list(origin.shape)}")
        start = origin.unsqueeze(1)
    disp = torch.linalg.vector_norm(end - start, dim=-1)  # [B, K]

    columns = [
        p_bb,
        sorted_bb,
        h_bb[:, None],
        p_tr,
        sorted_tr,
        h_tr[:, None],
        spearman(p_bb, p_tr)[:, None],
        _kl_bits(p_bb, p_tr)[:, None],
        _kl_bits(p_tr, p_bb)[:, None],
        (h_tr - h_bb)[:, None],
        margin(sorted_bb)[:, None],
        margin(sorted_tr)[:, None],
        p_tr.gather(-1, top_bb[:, None]),
        p_bb.gather(-1, top_tr[:, None]),
        _competition_rank(p_tr, top_bb)[:, None],
        _competition_rank(p_bb, top_tr)[:, None],
        disp.mean(-1, keepdim=True),
        disp.std(-1, unbiased=False, keepdim=True),
        torch.nn.functional.one_hot(agent_class, len(AGENT_CLASSES)).to(dtype),
    ]
    out = torch.cat(columns, dim=-1)
    expected = 4 * k + 19
    assert out.shape[1] == expected, (out.shape, expected)  # internal invariant of this module
    return out


def trust_latents(focal_embedding: torch.Tensor, scene_embedding: torch.Tensor, source: str = "forecast") -> torch.Tensor:
    """``[B, 2D]`` latent input: focal latent then scene-averaged latent (Table 3's 256 for D = 128).

    Raises:
        TrustInputError: zero-width, mismatched or non-finite latents; ``source`` names
            where they came from (e.g. the cache folder) in the message.
    """
    if focal_embedding.ndim != 2 or scene_embedding.ndim != 2:
        raise TrustInputError(
            f"{source}: Expected `focal_embedding` and `scene_embedding` of shape [B, D] but got "
            f"{tuple(focal_embedding.shape)} and {tuple(scene_embedding.shape)}"
        )
    if focal_embedding.shape[1] == 0 or scene_embedding.shape[1] == 0:
        raise TrustInputError(
            f"{source}: the backbone latents are empty (focal D={focal_embedding.shape[1]}, "
            f"scene D={scene_embedding.shape[1]}); the trust head needs the penultimate-layer latents. "
            "Re-run `tracs predict` with a BackboneWrapper whose latent hooks are configured."
        )
    if focal_embedding.shape != scene_embedding.shape:
        raise TrustInputError(
            f"{source}: `focal_embedding` {tuple(focal_embedding.shape)} and `scene_embedding` "
            f"{tuple(scene_embedding.shape)} must have the same shape"
        )
    latents = torch.cat([focal_embedding, scene_embedding], dim=-1).float()
    if not torch.isfinite(latents).all():
        rows = (~torch.isfinite(latents)).any(-1).nonzero().flatten()[:5].tolist()
        raise TrustInputError(f"{source}: latents hold NaN/inf (first rows {rows}); re-run the backbone")
    return latents


def focal_origins(scenes) -> torch.Tensor:  # noqa: ANN001 - Sequence[Scene], imported lazily by callers
    """``[B, 2]`` last observed focal positions of loaded scenes (the displacement origin)."""
    rows = []
    for scene in scenes:
        history = scene.focal_history
        last = history[-1]
        if not all(math.isfinite(float(v)) for v in last):
            raise TrustInputError(
                f"{scene.directory}: the focal agent is not observed at the last history step; "
                "AV2 focal agents must be observed at t = num_history_steps - 1"
            )
        rows.append([float(last[0]), float(last[1])])
    return torch.tensor(rows, dtype=torch.float64).reshape(-1, 2)
