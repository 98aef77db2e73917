"""Bad inputs give errors that name the argument, what was expected and what came."""

from __future__ import annotations

import pytest
import torch

from tracs_plugins.metrics import ForecastMetrics, forecast_metrics


def ok_inputs(b: int = 3, k: int = 6, t: int = 5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return torch.randn(b, k, t, 2), torch.full((b, k), 1.0 / k), torch.randn(b, t, 2)


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (lambda x, p, g: (x[..., 0], p, g), r"Expected `trajectories` to be of shape \[B, K, T, 2\]"),
        (lambda x, p, g: (x, p[:, :3], g), r"Expected `probabilities` to be of shape \[B, K\]"),
        (lambda x, p, g: (x, p, g[:, :2]), r"Expected `gt` to be of shape \[B, T, 2\]"),
        (lambda x, p, g: (x[:, :3], p[:, :3] * 2, g), r"at least k=6 modes but got K=3"),
        (lambda x, p, g: (x, p * 1.1, g), r"Expected `probabilities` to sum to 1 .* rows \[0, 1, 2\]"),
        (
            lambda x, p, g: (
                x,
                p.index_put((torch.tensor([1]), torch.tensor([0])), torch.tensor(float("nan"))),
                g,
            ),
            r"Expected `probabilities` to be finite .* rows \[1\]",
        ),
        (
            lambda x, p, g: (x.index_put((torch.tensor([2]),), torch.tensor(float("inf"))), p, g),
            r"Expected `trajectories` to be finite .* rows \[2\]",
        ),
        (
            lambda x, p, g: (x, p, g.index_put((torch.tensor([0]),), torch.tensor(float("nan")))),
            r"Expected `gt` to be finite",
        ),
    ],
)
def test_bad_inputs_raise(change, pattern) -> None:
    forecast_metrics(*ok_inputs(), k=6)  # the unchanged inputs pass
    x, p, g = change(*ok_inputs())
    with pytest.raises(ValueError, match=pattern):
        forecast_metrics(x, p, g, k=6)


def test_negative_probability_raises() -> None:
    x, p, g = ok_inputs()
    p = p.clone()
    p[0, 0], p[0, 1] = -0.1, p[0, 1] + 0.1
    with pytest.raises(ValueError, match="Expected `probabilities` to be non-negative"):
        forecast_metrics(x, p, g, k=6)


def test_renormalize_option_warns_and_matches() -> None:
    x, p, g = ok_inputs()
    with pytest.warns(UserWarning, match="renormalising"):
        out = forecast_metrics(x, p * 3, g, k=1, on_unnormalized="renormalize")
    ref = forecast_metrics(x, p, g, k=1)
    for key, value in ref.items():
        torch.testing.assert_close(out[key], value)
    with pytest.raises(ValueError, match="sum to 1"):
        forecast_metrics(x, torch.zeros_like(p), g, k=1, on_unnormalized="renormalize")


def test_bad_config_and_class_inputs() -> None:
    with pytest.raises(ValueError, match=r"Expected `ks` to be distinct positive ints but got \[0\]"):
        ForecastMetrics(ks=(0,))
    with pytest.raises(ValueError, match="Expected `classes`"):
        ForecastMetrics(classes=("truck",))
    with pytest.raises(ValueError, match="Expected `on_unnormalized` to be one of"):
        ForecastMetrics(on_unnormalized="ignore")
    m = ForecastMetrics()
    x, p, g = ok_inputs()
    with pytest.raises(ValueError, match="Expected `agent_class` to index"):
        m.update(x, p, g, torch.tensor([0, 1, 9]))
    with pytest.raises(ValueError, match="Expected `agent_class` names"):
        m.update(x, p, g, ["vehicle", "bus", "tram"])
    with pytest.raises(ValueError, match=r"Expected `agent_class` to have 3 entries"):
        m.update(x, p, g, torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="Expected `k` to be a positive int"):
        forecast_metrics(x, p, g, k=0)
    with pytest.raises(ValueError, match="Expected `gt_valid` to mark at least one"):
        forecast_metrics(x, p, g, k=1, gt_valid=torch.zeros(3, 5, dtype=torch.bool))
