"""Curl fields, the error-clamp channel, cursor transforms and the channel's passivity check.

Reference values are computed here independently of motorlab.tasks.reaching.engine: the channel
through a rotation into the line's own frame and numpy.cross, the passivity numbers by hand
from Colgate & Schenkel (1997, J. Robotic Systems 14(1): 37-47), b > K T / 2 + |B|.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.errors import EngineError
from motorlab.tasks.reaching.engine import (
    channel_force,
    channel_passivity,
    clamp_cursor,
    curl_matrix,
    field_force,
    perpendicular_error,
    rotate_cursor,
)

RNG_SEED = 20061


def _rot(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# Lines in several directions, and off the origin, so no test leans on a forward reach only.
LINES = [
    ((0.0, 0.0), (0.0, 0.1)),  # forward
    ((0.0, 0.0), (0.1, 0.0)),  # right
    ((0.02, -0.01), (-0.05, 0.06)),  # forward-left, off the origin
    ((0.1, 0.2), (0.1, 0.05)),  # backward
    ((-0.03, 0.04), (0.07, -0.02)),  # backward-right
]


@pytest.mark.parametrize("direction", ["cw", "ccw"])
def test_curl_force_is_perpendicular_to_velocity_and_does_no_work(direction):
    rng = np.random.default_rng(RNG_SEED)
    v = rng.normal(scale=0.3, size=(200, 2))
    f = field_force(curl_matrix(15.0, direction), v)
    np.testing.assert_allclose(np.sum(f * v, axis=1), 0.0, atol=1e-14)
    np.testing.assert_allclose(
        np.linalg.norm(f, axis=1), 15.0 * np.linalg.norm(v, axis=1), rtol=1e-12
    )


def test_curl_sign_convention():
    forward = np.array([0.0, 0.5])
    np.testing.assert_allclose(curl_matrix(10.0, "cw"), [[0.0, 10.0], [-10.0, 0.0]])
    np.testing.assert_allclose(curl_matrix(10.0, "ccw"), curl_matrix(10.0, "cw").T)
    # cw pushes a forward movement to the right (+x), ccw to the left (-x).
    np.testing.assert_allclose(field_force(curl_matrix(10.0, "cw"), forward), [5.0, 0.0])
    np.testing.assert_allclose(field_force(curl_matrix(10.0, "ccw"), forward), [-5.0, 0.0])
    # cw: the force is the velocity turned 90 degrees clockwise, i.e. by -pi/2.
    v = np.array([0.3, -0.2])
    np.testing.assert_allclose(
        field_force(curl_matrix(2.0, "cw"), v), 2.0 * _rot(-math.pi / 2) @ v, atol=1e-15
    )
    np.testing.assert_allclose(
        field_force(curl_matrix(2.0, "ccw"), v), 2.0 * _rot(math.pi / 2) @ v, atol=1e-15
    )


def test_field_force_accepts_any_matrix_and_one_or_many_velocities():
    B = np.array([[-10.1, -11.2], [-11.2, 11.1]])  # a mixed viscous field
    v = np.array([[0.1, 0.2], [-0.3, 0.05]])
    np.testing.assert_allclose(field_force(B, v), np.array([B @ v[0], B @ v[1]]), rtol=1e-15)
    assert field_force(B, v[0]).shape == (2,)


def test_curl_rejects_an_unknown_direction_with_a_near_match():
    with pytest.raises(EngineError, match="did you mean 'ccw'"):
        curl_matrix(10.0, "CCW")


@pytest.mark.parametrize("start,target", LINES)
def test_channel_force_is_zero_on_the_line_and_restoring_off_it(start, target):
    s, t = np.array(start), np.array(target)
    u = (t - s) / np.linalg.norm(t - s)
    n = np.array([-u[1], u[0]])
    along = s + np.linspace(-0.5, 1.5, 9)[:, None] * (t - s)
    v_along = np.outer(np.linspace(-0.4, 0.4, 9), u)  # moving along the line: free
    np.testing.assert_allclose(channel_force(along, v_along, s, t, 2000.0, 20.0), 0.0, atol=1e-12)
    for side in (+1.0, -1.0):
        off = along + side * 0.004 * n
        f = channel_force(off, np.zeros_like(off), s, t, 2000.0, 20.0)
        # Pushes back towards the line, with no component along it.
        assert np.all(np.sum(f * (side * n), axis=1) < 0)
        np.testing.assert_allclose(f @ u, 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(f, axis=1), 2000.0 * 0.004, rtol=1e-9)


@pytest.mark.parametrize("start,target", LINES)
def test_channel_force_matches_an_independent_rotation_into_the_line_frame(start, target):
    rng = np.random.default_rng(RNG_SEED)
    s, t = np.array(start), np.array(target)
    p = s + rng.normal(scale=0.05, size=(50, 2))
    v = rng.normal(scale=0.3, size=(50, 2))
    k, b = 3500.0, 12.5
    theta = math.atan2(t[1] - s[1], t[0] - s[0])
    to_line = _rot(-theta)  # line along +x', its left normal along +y'
    p_line = (p - s) @ to_line.T
    v_line = v @ to_line.T
    f_line = np.stack([np.zeros(50), -(k * p_line[:, 1] + b * v_line[:, 1])], axis=1)
    expected = f_line @ _rot(theta).T
    np.testing.assert_allclose(channel_force(p, v, s, t, k, b), expected, rtol=0, atol=1e-12)
    # The signed distance as a 2-D cross product of the direction with the offset.
    u = (t - s) / np.linalg.norm(t - s)
    r = p - s
    d_cross = u[0] * r[:, 1] - u[1] * r[:, 0]
    np.testing.assert_allclose(perpendicular_error(p, s, t), d_cross, rtol=0, atol=1e-12)
    np.testing.assert_allclose(perpendicular_error(p, s, t), p_line[:, 1], rtol=0, atol=1e-12)


def test_perpendicular_error_sign_is_positive_to_the_left():
    # Forward reach: left is -x.
    assert float(perpendicular_error([-0.01, 0.05], [0, 0], [0, 0.1])) == pytest.approx(0.01)
    assert float(perpendicular_error([0.01, 0.05], [0, 0], [0, 0.1])) == pytest.approx(-0.01)
    assert perpendicular_error([[0.01, 0.05]] * 3, [0, 0], [0, 0.1]).shape == (3,)


def test_channel_rejects_a_line_without_direction_and_negative_stiffness():
    with pytest.raises(EngineError, match="target: must differ from start"):
        channel_force([0, 0], [0, 0], [0.1, 0.1], [0.1, 0.1], 1000.0, 1.0)
    with pytest.raises(EngineError, match="stiffness_n_per_m"):
        channel_force([0, 0], [0, 0], [0, 0], [0, 0.1], -1.0, 1.0)
    with pytest.raises(EngineError, match=r"position: expected shape \(2,\) or \(N, 2\)"):
        perpendicular_error([0, 0, 0], [0, 0], [0, 0.1])


@pytest.mark.parametrize("angle", [math.radians(30), math.radians(-45), 2.5])
def test_rotated_cursor_keeps_distance_and_turns_by_the_angle(angle):
    rng = np.random.default_rng(RNG_SEED)
    start = np.array([0.02, -0.03])
    hand = start + rng.normal(scale=0.08, size=(40, 2))
    cursor = rotate_cursor(hand, start, angle)
    r_h, r_c = hand - start, cursor - start
    np.testing.assert_allclose(np.linalg.norm(r_c, axis=1), np.linalg.norm(r_h, axis=1), rtol=1e-12)
    turned = np.arctan2(r_c[:, 1], r_c[:, 0]) - np.arctan2(r_h[:, 1], r_h[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (turned - angle))), 0.0, atol=1e-12)
    # Counter-clockwise positive: a forward hand under +90 degrees shows the cursor on the left.
    np.testing.assert_allclose(
        rotate_cursor([0.0, 0.1], [0.0, 0.0], math.pi / 2), [-0.1, 0.0], atol=1e-15
    )


@pytest.mark.parametrize("start,target", LINES)
def test_clamp_cursor_lies_on_the_line_at_the_hands_distance(start, target):
    rng = np.random.default_rng(RNG_SEED)
    s, t = np.array(start), np.array(target)
    hand = s + rng.normal(scale=0.08, size=(40, 2))
    cursor = clamp_cursor(hand, s, t)
    np.testing.assert_allclose(perpendicular_error(cursor, s, t), 0.0, atol=1e-15)
    np.testing.assert_allclose(
        np.linalg.norm(cursor - s, axis=1), np.linalg.norm(hand - s, axis=1), rtol=1e-12
    )
    # On the target's side of the start, never behind it.
    assert np.all((cursor - s) @ (t - s) >= 0)
    np.testing.assert_allclose(clamp_cursor(s, s, t), s)


def test_passivity_against_hand_computed_numbers():
    # K = 2000 N/m at 1 kHz: K T / 2 = 2000 * 0.001 / 2 = 1.0 N s/m; plus |B| = 0.5 -> 1.5.
    ok, margin, message = channel_passivity(2000.0, 1000.0, 2.0, -0.5)
    assert ok and margin == pytest.approx(0.5, abs=1e-12)
    assert "1.5 N s/m" in message and "\n" not in message
    # Same wall with 1.2 N s/m of device damping: 1.2 - 1.5 = -0.3, not passive.  The stiffness
    # that would pass is 2 (1.2 - 0.5) / 0.001 = 1400 N/m, the rate K / (2 (1.2 - 0.5)) = 1428.57 Hz.
    ok, margin, message = channel_passivity(2000.0, 1000.0, 1.2, 0.5)
    assert not ok and margin == pytest.approx(-0.3, abs=1e-12)
    assert "1400 N/m" in message and "1428.57 Hz" in message and "\n" not in message
    # Virtual damping above the device's: no stiffness passes; lower the damping.
    ok, margin, message = channel_passivity(500.0, 4000.0, 0.2, 0.3)
    assert not ok and margin == pytest.approx(0.2 - (500.0 / 4000.0 / 2.0 + 0.3), abs=1e-12)
    assert "lower the virtual damping below 0.2 N s/m" in message
    # Exactly on the boundary is not passive (the condition is strict).
    ok, margin, _ = channel_passivity(1000.0, 500.0, 1.0, 0.0)
    assert not ok and margin == pytest.approx(0.0, abs=1e-15)


def test_passivity_rejects_a_non_positive_rate():
    with pytest.raises(EngineError, match="rate_hz"):
        channel_passivity(1000.0, 0.0, 1.0, 0.0)
