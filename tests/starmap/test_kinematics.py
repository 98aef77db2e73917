"""Kinematics: closed forms on simple motions and a brute-force loop on random ones."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracs_plugins.starmap import kinematics

from .reference import reference_kinematics


def test_straight_constant_speed() -> None:
    dt = 0.1
    pts = np.arange(-2, 20)[:, None] * np.array([1.0, 0.0])  # 10 m/s along x
    kin = kinematics(pts[None, 2:], pts[:2], dt, 0.5)
    np.testing.assert_allclose(kin.speed, 36.0)
    np.testing.assert_allclose(kin.acceleration, 0.0, atol=1e-9)
    np.testing.assert_allclose(kin.yaw_rate, 0.0, atol=1e-9)


def test_circle_yaw_rate_is_speed_over_radius() -> None:
    dt, radius, omega = 0.1, 20.0, 0.5  # rad/s
    ang = omega * dt * np.arange(-2, 30)
    pts = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    kin = kinematics(pts[None, 2:], pts[:2], dt, 0.5)
    np.testing.assert_allclose(kin.yaw_rate, omega, rtol=1e-9)
    chord = 2 * radius * np.sin(omega * dt / 2) / dt
    np.testing.assert_allclose(kin.speed, chord * 3.6, rtol=1e-9)


def test_uniform_acceleration_in_kmh_per_s() -> None:
    dt, a = 0.1, 2.0  # m/s^2
    t = dt * np.arange(-2, 30)
    x = 5.0 * t + 0.5 * a * t**2
    pts = np.stack([x, np.zeros_like(x)], axis=1)
    kin = kinematics(pts[None, 2:], pts[:2], dt, 0.5)
    np.testing.assert_allclose(kin.acceleration, a * 3.6, rtol=1e-6)


def test_missing_history_is_extrapolated_not_nan() -> None:
    pts = np.arange(10)[:, None] * np.array([0.5, 0.0])
    kin = kinematics(pts[None], np.full((50, 2), np.nan), 0.1, 0.5)
    assert np.all(np.isfinite(kin.speed)) and np.allclose(kin.speed, 18.0)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 100_000), st.floats(0.0, 1.0))
def test_matches_loop_reference(seed: int, min_speed: float) -> None:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(0, 0.6, (3, 14, 2)), axis=1)
    hist = pts[0, :2]
    traj = pts[:, 2:] - pts[:, 2:3] + pts[0, 2]
    kin = kinematics(traj, hist, 0.1, min_speed)
    ref = reference_kinematics(traj, hist, 0.1, min_speed)
    for name in ref:
        np.testing.assert_allclose(getattr(kin, name), ref[name], atol=1e-9, err_msg=name)
