"""The trust MLP has exactly appendix B.3's layers."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tracs_plugins.trust.features import TrustInputError
from tracs_plugins.trust.network import TrustHead


def test_layers_are_the_papers():
    head = TrustHead(num_features=43, latent_dim=128)
    emb = list(head.embedding)
    assert [type(m) for m in emb] == [nn.BatchNorm1d, nn.Linear, nn.ReLU, nn.Dropout]
    assert emb[0].num_features == 256 and (emb[1].in_features, emb[1].out_features) == (256, 32)
    assert emb[3].p == 0.5
    trunk = list(head.trunk)
    assert [type(m) for m in trunk] == [nn.BatchNorm1d, nn.Linear, nn.ReLU, nn.Dropout, nn.Linear, nn.ReLU,
                                        nn.Dropout, nn.Linear]
    assert trunk[0].num_features == 75
    assert [(m.in_features, m.out_features) for m in trunk if isinstance(m, nn.Linear)] == [(75, 128), (128, 64), (64, 1)]
    assert [m.p for m in trunk if isinstance(m, nn.Dropout)] == [0.3, 0.2]


def test_output_is_a_probability_and_logits_match():
    torch.manual_seed(0)
    head = TrustHead(latent_dim=16).eval()
    f, z = torch.randn(9, 43) * 5, torch.randn(9, 32)
    w = head(f, z)
    assert w.shape == (9,) and bool(((w > 0) & (w < 1)).all())
    assert torch.allclose(torch.sigmoid(head.logits(f, z)), w)


def test_wrong_latent_size_is_explained():
    head = TrustHead(latent_dim=16)
    with pytest.raises(TrustInputError, match="another backbone"):
        head(torch.zeros(2, 43), torch.zeros(2, 24))
