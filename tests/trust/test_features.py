"""Trust features against a per-scenario brute-force reference (numpy/scipy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import spearmanr

from tracs_plugins.trust.features import (
    TRUST_FEATURE_NAMES,
    TrustInputError,
    trust_feature_names,
    trust_features,
    trust_latents,
)
from tracs_plugins.vocabulary import AGENT_CLASSES


def reference(p_bb, p_tr, traj, cls, origin):
    """One scenario, written the slow obvious way."""
    def h(p):
        return -sum(x * math.log2(x) for x in p if x > 0)

    def kl(p, q):
        return sum(a * (math.log2(a) - math.log2(max(b, 1e-12))) for a, b in zip(p, q, strict=True) if a > 0)

    def rank_of(scores, i):
        return 1 + sum(1 for s in scores if s > scores[i])

    k = len(p_bb)
    sb, st_ = sorted(p_bb, reverse=True), sorted(p_tr, reverse=True)
    ib, it = int(np.argmax(p_bb)), int(np.argmax(p_tr))
    if len(set(p_bb)) == 1 or len(set(p_tr)) == 1:
        rho = 0.0
    else:
        rho = float(spearmanr(p_bb, p_tr).statistic)
    disp = [math.dist(traj[j][-1], origin) for j in range(k)]
    onehot = [1.0 if c == cls else 0.0 for c in range(len(AGENT_CLASSES))]
    return [*p_bb, *sb, h(p_bb), *p_tr, *st_, h(p_tr), rho, kl(p_bb, p_tr), kl(p_tr, p_bb), h(p_tr) - h(p_bb),
            sb[0] - sb[1], st_[0] - st_[1], p_tr[ib], p_bb[it], rank_of(p_tr, ib), rank_of(p_bb, it),
            float(np.mean(disp)), float(np.std(disp)), *onehot]


def test_names_are_the_papers_43_in_fixed_order():
    assert len(TRUST_FEATURE_NAMES) == 43 == len(set(TRUST_FEATURE_NAMES))
    assert TRUST_FEATURE_NAMES[:2] == ("bb_score_1", "bb_score_2")
    assert TRUST_FEATURE_NAMES[-5:] == tuple(f"class_{c}" for c in AGENT_CLASSES)
    assert len(trust_feature_names(3)) == 4 * 3 + 19


# scores from a small lattice so ties (shared ranks, equal argmax) really occur
_prob_rows = st.lists(st.integers(0, 4), min_size=6, max_size=6).filter(lambda r: sum(r) > 0)


@settings(max_examples=60, deadline=None)
@given(
    bb=st.lists(_prob_rows, min_size=1, max_size=4),
    tr_seed=st.integers(0, 10_000),
    data=st.data(),
)
def test_matches_bruteforce_reference(bb, tr_seed, data):
    b = len(bb)
    tr = [data.draw(_prob_rows) for _ in range(b)]
    p_bb = torch.tensor(bb, dtype=torch.float64)
    p_bb = p_bb / p_bb.sum(-1, keepdim=True)
    p_tr = torch.tensor(tr, dtype=torch.float64)
    p_tr = p_tr / p_tr.sum(-1, keepdim=True)
    g = torch.Generator().manual_seed(tr_seed)
    traj = torch.randn(b, 6, 5, 2, generator=g, dtype=torch.float64) * 10
    origin = torch.randn(b, 2, generator=g, dtype=torch.float64)
    cls = torch.randint(0, 5, (b,), generator=g)
    got = trust_features(p_bb, p_tr, traj, cls, origin).numpy()
    for i in range(b):
        want = reference(p_bb[i].tolist(), p_tr[i].tolist(), traj[i].tolist(), int(cls[i]), origin[i].tolist())
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-9)


def test_origin_default_is_each_candidates_first_point():
    traj = torch.zeros(1, 6, 4, 2)
    traj[0, :, :, 0] = torch.arange(1.0, 5.0)  # every candidate moves from x=1 to x=4
    p = torch.full((1, 6), 1 / 6)
    f = trust_features(p, p, traj, torch.tensor([0]))
    i = TRUST_FEATURE_NAMES.index("endpoint_disp_mean")
    assert f[0, i] == pytest.approx(3.0)
    f0 = trust_features(p, p, traj, torch.tensor([0]), origin=torch.zeros(1, 2))
    assert f0[0, i] == pytest.approx(4.0)
    assert f0[0, TRUST_FEATURE_NAMES.index("spearman_bb_tr")] == 0.0  # constant scores: no ranking


def test_bad_inputs_name_the_field():
    p = torch.full((2, 6), 1 / 6)
    traj = torch.zeros(2, 6, 3, 2)
    with pytest.raises(TrustInputError, match="agent_class"):
        trust_features(p, p, traj, torch.tensor([0, 7]))
    with pytest.raises(TrustInputError, match="p_tracs"):
        trust_features(p, p[:, :5], traj, torch.tensor([0, 1]))
    with pytest.raises(TrustInputError, match="NaN"):
        trust_features(p, torch.full((2, 6), float("nan")), traj, torch.tensor([0, 1]))


def test_latents_concatenate_and_reject_empty_ones():
    f, s = torch.randn(3, 4), torch.randn(3, 4)
    assert torch.equal(trust_latents(f, s), torch.cat([f, s], -1))
    with pytest.raises(TrustInputError, match="latents are empty"):
        trust_latents(torch.zeros(3, 0), torch.zeros(3, 0), "cache/val")
    with pytest.raises(TrustInputError, match="same shape"):
        trust_latents(f, torch.randn(3, 5))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.sampled_from([1, 2, 3, 5, 8]), min_size=6, max_size=6),
       st.lists(st.sampled_from([1, 2, 4]), min_size=6, max_size=6), st.integers(0, 2**31 - 1))
def test_the_cached_and_the_live_copy_of_scores_rank_alike(bb: list[int], tr: list[int], seed: int) -> None:
    """The gate is fitted on a prediction cache (probabilities stored in float32) and applied by the callback to
    the same numbers in float64: the rank features must agree (ranked in float64, near-ties broke differently
    and flipped 8 of 400 QCNet gate decisions)."""
    from tracs_plugins.trust.features import trust_features

    g = torch.Generator().manual_seed(seed)
    # near-ties as TraCS makes them: scores that differ in the last float64 digits only
    p_bb = torch.tensor([bb], dtype=torch.float64) * (1 + 1e-9 * torch.randn(1, 6, generator=g, dtype=torch.float64))
    p_tr = torch.tensor([tr], dtype=torch.float64) * (1 + 1e-9 * torch.randn(1, 6, generator=g, dtype=torch.float64))
    p_bb, p_tr = p_bb / p_bb.sum(), p_tr / p_tr.sum()
    traj = torch.randn(1, 6, 5, 2, generator=g, dtype=torch.float64)
    cls = torch.zeros(1, dtype=torch.long)
    live = trust_features(p_bb, p_tr, traj, cls).float()  # the callback: float64
    cached = trust_features(p_bb.float(), p_tr.float(), traj.float(), cls).float()  # the cache: float32 storage
    ranks = [TRUST_FEATURE_NAMES.index(n) for n in TRUST_FEATURE_NAMES if "rank" in n]
    assert torch.equal(live[:, ranks], cached[:, ranks]), [TRUST_FEATURE_NAMES[i] for i in ranks]
    rho = TRUST_FEATURE_NAMES.index("spearman_bb_tr")  # ranks tied alike: equal up to float32 arithmetic
    assert abs(float(live[0, rho] - cached[0, rho])) < 1e-6
    assert torch.allclose(live, cached, rtol=1e-5, atol=1e-6)
