"""The ``paper`` metric convention (the TraCS authors' evaluation script) against plain numpy.

The authors' script computes, per scenario with K = 6 modes: minADE6 = min over modes of the
ADE and minFDE6 = min over modes of the FDE (independent minima), brier-minADE6 at the
ADE-argmin mode, brier-minFDE6 at the FDE-argmin mode, MR6 = min over modes of "FDE > 2 m",
and every k = 1 metric at the most probable mode (``argmax``). The cases below are built so
that the AV2 convention (everything at the FDE-best mode) gives different numbers.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tracs_plugins.metrics import METRIC_CONVENTIONS, ForecastMetrics, best_mode, forecast_metrics
from tracs_plugins.pipeline.postprocess import TraCSPostProcessor


def _paper_numpy(traj: np.ndarray, prob: np.ndarray, gt: np.ndarray) -> dict[str, np.ndarray]:
    """The authors' per-scenario numbers, written directly with numpy (K modes, k in {1, K})."""
    out: dict[str, list[float]] = {}
    for b in range(traj.shape[0]):
        err = np.linalg.norm(traj[b] - gt[b][None], axis=-1)  # [K, T]
        ade, fde, p = err.mean(-1), err[:, -1], prob[b]
        top = int(p.argmax())
        ia, jf = int(ade.argmin()), int(fde.argmin())
        row = {
            "minADE6": ade.min(), "minFDE6": fde.min(), "MR6": float((fde > 2.0).min()),
            "brier_minADE6": ade[ia] + (1 - p[ia]) ** 2, "brier_minFDE6": fde[jf] + (1 - p[jf]) ** 2,
            "minADE1": ade[top], "minFDE1": fde[top], "MR1": float(fde[top] > 2.0),
            "brier_minADE1": ade[top] + (1 - p[top]) ** 2, "brier_minFDE1": fde[top] + (1 - p[top]) ** 2,
        }
        for key, v in row.items():
            out.setdefault(key, []).append(float(v))
    return {k: np.asarray(v) for k, v in out.items()}


def _case_diverging() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two scenarios, K = 6, T = 4: the ADE-best mode is not the FDE-best one.

    Scenario 0: mode 0 hugs the truth until the last step and ends 3 m off (best ADE, bad
    FDE); mode 1 is 1 m off everywhere (FDE-best). Scenario 1: mode 2 is most probable and
    far off; modes 4 and 5 tie on FDE (the lower index wins); mode 3 is the ADE-best.
    """
    t = 4
    gt = np.zeros((2, t, 2))
    gt[:, :, 0] = np.arange(t)
    traj = np.repeat(gt[:, None], 6, axis=1).copy()
    traj[0, 0, -1, 1] += 3.0  # ADE 0.75, FDE 3
    traj[0, 1, :, 1] += 1.0  # ADE 1, FDE 1
    traj[0, 2:, :, 1] += 5.0
    traj[1, :, :, 1] += 6.0
    traj[1, 2, :, 1] += 10.0  # the most probable mode is bad
    traj[1, 3, :, 1] = [0.0, 0.0, 0.0, 4.0]  # ADE 1, FDE 4: the ADE-best
    traj[1, 4, :, 1] = [3.0, 3.0, 3.0, 1.5]  # FDE 1.5, ADE 2.625
    traj[1, 5, :, 1] = [2.5, 2.5, 2.5, 1.5]  # FDE 1.5 (tie with 4), ADE 2.25
    prob = np.array([[0.1, 0.5, 0.1, 0.1, 0.1, 0.1], [0.05, 0.05, 0.4, 0.1, 0.15, 0.25]])
    return traj, prob, gt


def test_paper_convention_matches_numpy_and_differs_from_av2() -> None:
    traj, prob, gt = _case_diverging()
    want = _paper_numpy(traj, prob, gt)
    for k in (1, 6):
        got = forecast_metrics(traj, prob, gt, k=k, convention="paper")
        for name in ("minADE", "minFDE", "MR", "brier_minADE", "brier_minFDE"):
            np.testing.assert_allclose(got[name].numpy(), want[f"{name}{k}"], rtol=0, atol=1e-12, err_msg=name)
    paper6 = forecast_metrics(traj, prob, gt, k=6, convention="paper")
    av2_6 = forecast_metrics(traj, prob, gt, k=6)
    # AV2: ADE of the FDE-best mode (1.0; in scenario 1 the FDE tie 4/5 goes to the more probable
    # mode 5, ADE 2.25); paper: independent minima (0.75, 1.0)
    np.testing.assert_allclose(av2_6["minADE"].numpy(), [1.0, 2.25])
    np.testing.assert_allclose(paper6["minADE"].numpy(), [0.75, 1.0])
    np.testing.assert_allclose(paper6["brier_minADE"].numpy(), [0.75 + 0.81, 1.0 + 0.81])
    # same minFDE; the brier term of the tie differs: paper takes mode 4 (lower index, p 0.15)
    np.testing.assert_allclose(paper6["minFDE"].numpy(), av2_6["minFDE"].numpy())
    np.testing.assert_allclose(paper6["brier_minFDE"].numpy(), [1.25, 1.5 + 0.85**2])
    np.testing.assert_allclose(av2_6["brier_minFDE"].numpy(), [1.25, 1.5 + 0.75**2])
    assert best_mode(traj, prob, gt, 6, convention="paper").tolist() == [1, 4]
    # k = 1 is the most probable mode under both conventions
    for name, v in forecast_metrics(traj, prob, gt, k=1, convention="paper").items():
        np.testing.assert_allclose(v.numpy(), forecast_metrics(traj, prob, gt, k=1)[name].numpy(), err_msg=name)


def test_paper_fde_tie_goes_to_the_lower_index_not_the_more_probable() -> None:
    """numpy ``argmin`` (the authors' script) breaks a tie by mode index; AV2 by probability order."""
    gt = np.zeros((1, 2, 2))
    traj = np.zeros((1, 6, 2, 2)) + 10.0
    traj[0, 1] = [[1.0, 0.0], [1.0, 0.0]]  # FDE 1, p = 0.1
    traj[0, 3] = [[1.0, 0.0], [1.0, 0.0]]  # FDE 1, p = 0.4
    prob = np.array([[0.1, 0.1, 0.1, 0.4, 0.2, 0.1]])
    paper = forecast_metrics(traj, prob, gt, k=6, convention="paper")
    av2 = forecast_metrics(traj, prob, gt, k=6)
    assert float(paper["brier_minFDE"][0]) == pytest.approx(1 + 0.9**2)
    assert float(av2["brier_minFDE"][0]) == pytest.approx(1 + 0.6**2)
    np.testing.assert_allclose(paper["brier_minFDE"].numpy(), _paper_numpy(traj, prob, gt)["brier_minFDE6"])


def test_paper_intermediate_k_uses_only_the_k_most_probable() -> None:
    traj, prob, gt = _case_diverging()
    got = forecast_metrics(traj, prob, gt, k=2, convention="paper")
    err = np.linalg.norm(traj - gt[:, None], axis=-1)
    for b in range(2):
        cand = np.argsort(-prob[b], kind="stable")[:2]
        ade, fde = err[b].mean(-1), err[b][:, -1]
        assert float(got["minADE"][b]) == pytest.approx(ade[cand].min())
        assert float(got["minFDE"][b]) == pytest.approx(fde[cand].min())


@pytest.mark.parametrize("seed", range(5))
def test_paper_random_forecasts_match_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    traj = rng.normal(size=(40, 6, 12, 2)) * 3
    traj[:, 5] = np.round(traj[:, 4], 0)  # near-ties
    prob = rng.dirichlet(np.ones(6), size=40)
    gt = rng.normal(size=(40, 12, 2))
    want = _paper_numpy(traj, prob, gt)
    for k in (1, 6):
        got = forecast_metrics(torch.from_numpy(traj), torch.from_numpy(prob), torch.from_numpy(gt), k=k,
                               convention="paper")
        for name in ("minADE", "minFDE", "MR", "brier_minADE", "brier_minFDE"):
            np.testing.assert_allclose(got[name].numpy(), want[f"{name}{k}"], atol=1e-12, err_msg=name)


def test_metric_class_and_postprocessor_take_the_convention() -> None:
    traj, prob, gt = _case_diverging()
    want = _paper_numpy(traj, prob, gt)
    metric = ForecastMetrics(ks=(1, 6), convention="paper")
    assert metric.convention == "paper"
    metric.update(torch.from_numpy(traj), torch.from_numpy(prob), torch.from_numpy(gt), torch.tensor([0, 4]))
    out = metric.compute()
    assert float(out["minADE6/overall"]) == pytest.approx(want["minADE6"].mean())
    assert float(out["bMinADE6/pedestrian"]) == pytest.approx(want["brier_minADE6"][1])
    assert float(ForecastMetrics(ks=(6,)).convention == "av2")
    with pytest.raises(ValueError, match=r"Expected `convention` to be one of \['av2', 'paper'\] but got 'mean'"):
        ForecastMetrics(convention="mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="convention"):
        forecast_metrics(traj, prob, gt, k=6, convention="AV2")  # type: ignore[arg-type]
    assert METRIC_CONVENTIONS == ("av2", "paper")
    post = TraCSPostProcessor(w=0.0, convention="paper")
    assert post.convention == "paper"
    with pytest.raises(ValueError, match="convention"):
        TraCSPostProcessor(convention="x")  # type: ignore[arg-type]


def test_postprocessor_rows_follow_the_convention() -> None:
    from tracs_plugins.contracts import Forecast, GroundTruth

    traj, prob, gt = _case_diverging()
    fc = Forecast(["a", "b"], ["1", "2"], torch.tensor([0, 4]), torch.from_numpy(traj), torch.from_numpy(prob),
                  torch.zeros(2, 1), torch.zeros(2, 1))
    truth = GroundTruth(torch.from_numpy(gt), torch.ones(2, gt.shape[1], dtype=torch.bool))
    p = torch.from_numpy(prob)
    want = _paper_numpy(traj, prob, gt)
    rows = TraCSPostProcessor(w=1.0, convention="paper").metrics(fc, truth, p, p)
    np.testing.assert_allclose(rows["base_minADE6"], want["minADE6"])
    np.testing.assert_allclose(rows["tracs_bMinADE6"], want["brier_minADE6"])
    av2_rows = TraCSPostProcessor(w=1.0).metrics(fc, truth, p, p)
    assert not np.allclose(av2_rows["base_minADE6"], rows["base_minADE6"])
