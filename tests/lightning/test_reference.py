"""Built-in backbones: shapes from config, WTA loss semantics, and the CV rollout's kinematics."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from backbones.constant_velocity import ConstantVelocityForecaster
from backbones.reference import HOOKS, ReferenceForecaster, wta_loss
from tracs_plugins.lightning import AV2DataModule


@pytest.fixture(scope="module")
def batch(synthetic_root: Path) -> dict:
    dm = AV2DataModule(synthetic_root, batch_size=8)
    dm.setup("fit")
    return next(iter(dm.train_dataloader()))


@pytest.mark.parametrize("k,t", [(6, 60), (3, 20)])
def test_reference_shapes_follow_config(synthetic_root: Path, k: int, t: int) -> None:
    dm = AV2DataModule(synthetic_root, batch_size=4, num_future_steps=t)
    dm.setup("test")
    b = next(iter(dm.test_dataloader()))
    model = ReferenceForecaster(num_modes=k, num_future_steps=t, hidden_dim=32, num_heads=2)
    out = model(b)
    assert out["trajectories"].shape == (4, k, t, 2)
    assert out["logits"].shape == (4, k)
    assert out["focal_embedding"].shape == (4, 32) and out["scene_embedding"].shape == (4, 32)
    for path in HOOKS.values():
        model.get_submodule(path)  # the documented hook paths exist


def test_default_latents_are_128d(batch: dict) -> None:
    out = ReferenceForecaster()(batch)
    assert out["focal_embedding"].shape[-1] == 128 and out["scene_embedding"].shape[-1] == 128


def test_history_length_mismatch_is_explained(batch: dict) -> None:
    with pytest.raises(ValueError, match="num_history_steps=20"):
        ReferenceForecaster(num_history_steps=20)(batch)


def test_wta_picks_the_lowest_ade_mode() -> None:
    target = torch.zeros(2, 5, 2)
    traj = torch.stack([torch.full((5, 2), 3.0), torch.full((5, 2), 0.5), torch.full((5, 2), 1.0)])[None].repeat(2, 1, 1, 1)
    traj[1, 2] = 0.1  # scenario 1: mode 2 is best
    valid = torch.ones(2, 5, dtype=torch.bool)
    out = wta_loss(traj, torch.zeros(2, 3), target, valid)
    assert out["winner"].tolist() == [1, 2]
    # a scenario without any valid step contributes nothing
    valid[1] = False
    out2 = wta_loss(traj, torch.zeros(2, 3), target, valid)
    only_first = wta_loss(traj[:1], torch.zeros(1, 3), target[:1], valid[:1])
    assert torch.allclose(out2["loss"], only_first["loss"])
    with pytest.raises(ValueError, match="num_future_steps"):
        wta_loss(traj, torch.zeros(2, 3), torch.zeros(2, 7, 2), torch.ones(2, 7, dtype=torch.bool))


def test_reference_learns_a_batch(batch: dict) -> None:
    torch.manual_seed(0)
    model = ReferenceForecaster(hidden_dim=32, num_heads=2, dropout=0.0)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        loss = model.loss(model(batch), batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.6 * losses[0]


def test_constant_velocity_is_exact_on_straight_uniform_motion() -> None:
    h, t, dt = 10, 8, 0.1
    v = torch.tensor([3.0, -1.0])
    hist = (torch.arange(h, dtype=torch.float)[:, None] - (h - 1)) * dt * v  # ends at the origin
    batch = {"agent_positions": hist[None, None], "agent_valid": torch.ones(1, 1, h, dtype=torch.bool),
             "agent_mask": torch.ones(1, 1, dtype=torch.bool)}
    model = ConstantVelocityForecaster(num_future_steps=t, dt=dt)
    out = model(batch)
    expected = torch.arange(1, t + 1, dtype=torch.float)[:, None] * dt * v
    torch.testing.assert_close(out["trajectories"][0, 0], expected, atol=1e-5, rtol=0)
    # a turning mode keeps its speed and turns by yaw_rate * time
    turn = out["trajectories"][0, 3]
    steps = torch.diff(torch.cat([torch.zeros(1, 2), turn]), dim=0)
    torch.testing.assert_close(steps.norm(dim=-1), torch.full((t,), float(v.norm() * dt)), atol=1e-3, rtol=0)
    heading = torch.atan2(steps[:, 1], steps[:, 0])
    rate = torch.diff(heading) / dt
    torch.testing.assert_close(rate, torch.full((t - 1,), 0.2), atol=1e-3, rtol=0)
    probs = torch.softmax(out["logits"], -1)
    torch.testing.assert_close(probs[0, 0], torch.tensor(0.5))


def test_constant_velocity_ignores_unobserved_steps() -> None:
    h = 6
    pos = torch.zeros(1, 1, h, 2)
    pos[0, 0, :, 0] = torch.arange(h, dtype=torch.float) * 0.2 - 1.0
    valid = torch.ones(1, 1, h, dtype=torch.bool)
    pos[0, 0, 2] = 99.0  # garbage where not observed
    valid[0, 0, 2] = False
    model = ConstantVelocityForecaster(num_future_steps=3, velocity_window=5)
    out = model({"agent_positions": pos, "agent_valid": valid, "agent_mask": torch.ones(1, 1, dtype=torch.bool)})
    torch.testing.assert_close(out["focal_embedding"][0, 2:4], torch.tensor([2.0, 0.0]), atol=1e-5, rtol=0)


def test_mode_spec_errors() -> None:
    with pytest.raises(ValueError, match="equal length"):
        ConstantVelocityForecaster(speed_factors=(1.0,), yaw_rates=(0.0, 0.1))
    with pytest.raises(ValueError, match="positive `mode_probabilities`"):
        ConstantVelocityForecaster(speed_factors=(1.0, 1.0), yaw_rates=(0.0, 0.1), mode_probabilities=(1.0, 0.0))
