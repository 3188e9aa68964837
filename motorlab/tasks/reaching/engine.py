"""Planar reaching: viscous curl fields, an error-clamp channel, and cursor transforms.

Pure functions on 2-D vectors.  Every point or vector argument is an array of shape (2,) or
(N, 2) (one row a sample), in a frame with x to the right and y forward (away from the body);
the last axis is (x, y).  Units: positions m, velocities m/s, forces N, viscous gains N s/m,
stiffness N/m, angles rad (counter-clockwise positive, seen from above).

A line ``start -> target`` has the unit direction ``u = (target - start) / |target - start|``
and the unit normal ``n = (-u_y, u_x)``, ``u`` turned 90 degrees counter-clockwise: the
signed perpendicular distance ``(p - start) . n`` is positive to the LEFT of the line seen
from the start looking at the target (for a forward reach, towards -x).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.errors import EngineError, did_you_mean

__all__ = [
    "channel_force",
    "channel_passivity",
    "clamp_cursor",
    "curl_matrix",
    "field_force",
    "perpendicular_error",
    "rotate_cursor",
]

_CURL_DIRECTIONS = ("cw", "ccw")


def _vectors(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """``value`` as a float array of shape (2,) or (N, 2), finite; an EngineError otherwise."""
    a = np.asarray(value, dtype=float)
    if a.ndim not in (1, 2) or a.shape[-1] != 2:
        raise EngineError(f"{name}: expected shape (2,) or (N, 2), found {a.shape}")
    if not np.all(np.isfinite(a)):
        raise EngineError(f"{name}: expected finite values, found {a.tolist()!r}")
    return a


def _finite(name: str, value: float, rule: str = "") -> float:
    v = float(value)
    ok = math.isfinite(v) and (rule != "> 0" or v > 0) and (rule != ">= 0" or v >= 0)
    if not ok:
        raise EngineError(
            f"{name}: expected a finite number{' ' + rule if rule else ''}, found {value!r}"
        )
    return v


def _line(start: ArrayLike, target: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """(start, unit direction u, unit left normal n) of the line start -> target."""
    s = _vectors("start", start)
    t = _vectors("target", target)
    d = t - s
    length = np.hypot(d[..., 0], d[..., 1])
    if np.any(length <= 0):
        raise EngineError(
            "target: must differ from start (the line start -> target has no direction)"
        )
    u = d / length[..., None]
    n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    return s, u, n


def curl_matrix(b_n_s_per_m: float, direction: Literal["cw", "ccw"] = "cw") -> NDArray[np.float64]:
    """The 2x2 viscous gain B of a curl field ``F = B v``, N s/m.

    ``"cw"`` is ``b [[0, 1], [-1, 0]]``: the force is the velocity turned 90 degrees
    clockwise and scaled by b, so a forward movement (+y) is pushed to the right (+x).
    ``"ccw"`` is its transpose, ``b [[0, -1], [1, 0]]``: the velocity turned 90 degrees
    counter-clockwise, a forward movement pushed to the left (-x).  Either does no work on
    the hand (``F . v = 0``): it deflects the movement without speeding or slowing it.

    Parameters
    ----------
    b_n_s_per_m : float
        Field gain in N s/m (finite; 0 gives the null field; a negative gain is the other
        direction and is accepted as such).
    direction : {"cw", "ccw"}
        Which way the force turns from the velocity, seen from above.

    Returns
    -------
    ndarray, shape (2, 2)
    """
    b = _finite("b_n_s_per_m", b_n_s_per_m)
    if direction not in _CURL_DIRECTIONS:
        raise EngineError(
            f"direction: expected one of {_CURL_DIRECTIONS}, found {direction!r}"
            + did_you_mean(str(direction), _CURL_DIRECTIONS)
        )
    cw = np.array([[0.0, 1.0], [-1.0, 0.0]])
    return b * (cw if direction == "cw" else cw.T)


def field_force(B: ArrayLike, velocity: ArrayLike) -> NDArray[np.float64]:
    """Force of a viscous field, ``F = B v``, N.

    Parameters
    ----------
    B : array_like, shape (2, 2)
        Viscous gain in N s/m (a curl field from :func:`curl_matrix`, or any other, e.g. a
        damping or a mixed field).
    velocity : array_like, shape (2,) or (N, 2)
        Hand velocity in m/s.

    Returns
    -------
    ndarray, the shape of ``velocity``
    """
    b = np.asarray(B, dtype=float)
    if b.shape != (2, 2) or not np.all(np.isfinite(b)):
        raise EngineError(f"B: expected a finite 2x2 matrix in N s/m, found shape {b.shape}")
    v = _vectors("velocity", velocity)
    return v @ b.T


def perpendicular_error(
    position: ArrayLike, start: ArrayLike, target: ArrayLike
) -> NDArray[np.float64]:
    """Signed perpendicular distance from the straight line start -> target, m.

    Positive to the left of the line seen from the start looking at the target (the sign of
    the unit normal ``n``, module docstring); the line extends beyond both ends.

    Parameters
    ----------
    position : array_like, shape (2,) or (N, 2)
        Hand positions in m.
    start, target : array_like, shape (2,) (or (N, 2), one line per sample)
        Ends of the line in m; they must differ.

    Returns
    -------
    ndarray
        A float array: shape () for one position, (N,) for N.
    """
    return distance_from_line(_vectors("position", position), start, target)


def distance_from_line(
    position: NDArray[np.float64], start: ArrayLike, target: ArrayLike
) -> NDArray[np.float64]:
    """:func:`perpendicular_error` of positions the caller has already checked (a finite float
    array of shape (2,) or (N, 2)): the line's ends are checked, the positions are not (a
    trial's measures check its samples once, and this skips a second pass over them)."""
    s, _, n = _line(start, target)
    return np.sum((position - s) * n, axis=-1)


def channel_force(
    position: ArrayLike,
    velocity: ArrayLike,
    start: ArrayLike,
    target: ArrayLike,
    stiffness_n_per_m: float,
    damping_n_s_per_m: float,
) -> NDArray[np.float64]:
    """Force of a stiff, damped error-clamp channel along the line start -> target, N.

    ``F = -(k d + b d_dot) n``: ``d`` is the signed perpendicular distance
    (:func:`perpendicular_error`), ``d_dot = v . n`` the perpendicular velocity and ``n`` the
    unit normal of the line.  The force is perpendicular to the line, so movement along it
    is free, and it is zero on the line at rest across it.

    Parameters
    ----------
    position, velocity : array_like, shape (2,) or (N, 2)
        Hand position in m and velocity in m/s.
    start, target : array_like, shape (2,)
        Ends of the channel's line in m; they must differ.
    stiffness_n_per_m : float
        Wall stiffness k in N/m (>= 0).
    damping_n_s_per_m : float
        Wall damping b in N s/m (>= 0).  Check the pair with :func:`channel_passivity`.

    Returns
    -------
    ndarray, shape (2,) or (N, 2)
    """
    k = _finite("stiffness_n_per_m", stiffness_n_per_m, ">= 0")
    b = _finite("damping_n_s_per_m", damping_n_s_per_m, ">= 0")
    p = _vectors("position", position)
    v = _vectors("velocity", velocity)
    s, _, n = _line(start, target)
    d = np.sum((p - s) * n, axis=-1)
    d_dot = np.sum(v * n, axis=-1)
    return -(k * d + b * d_dot)[..., None] * n


def rotate_cursor(hand: ArrayLike, start: ArrayLike, angle_rad: float) -> NDArray[np.float64]:
    """Cursor of a visuomotor rotation: the hand rotated about the start by ``angle_rad``.

    Counter-clockwise positive (seen from above, x right, y forward).  The cursor keeps the
    hand's distance from the start; only its direction turns.

    Parameters
    ----------
    hand : array_like, shape (2,) or (N, 2)
        Hand positions in m.
    start : array_like, shape (2,)
        Centre of rotation (the start position) in m.
    angle_rad : float
        Rotation in rad.

    Returns
    -------
    ndarray, the shape of ``hand``
    """
    a = _finite("angle_rad", angle_rad)
    h = _vectors("hand", hand)
    s = _vectors("start", start)
    c, si = math.cos(a), math.sin(a)
    rot = np.array([[c, -si], [si, c]])
    return s + (h - s) @ rot.T


def clamp_cursor(hand: ArrayLike, start: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Cursor of a visual error clamp: on the line start -> target, at the hand's distance.

    ``start + |hand - start| u`` whatever the hand's direction, so the cursor always moves
    straight towards the target and shows no directional error (it goes beyond the target
    when the hand does).  A hand on the start gives the start.

    Parameters
    ----------
    hand : array_like, shape (2,) or (N, 2)
        Hand positions in m.
    start, target : array_like, shape (2,)
        Ends of the line in m; they must differ.

    Returns
    -------
    ndarray, the shape of ``hand``
    """
    h = _vectors("hand", hand)
    s, u, _ = _line(start, target)
    r = h - s
    dist = np.hypot(r[..., 0], r[..., 1])
    return s + dist[..., None] * u


def channel_passivity(
    stiffness_n_per_m: float,
    rate_hz: float,
    device_damping_n_s_per_m: float,
    virtual_damping_n_s_per_m: float,
) -> tuple[bool, float, str]:
    """Colgate & Schenkel's discrete-time passivity condition for a virtual wall.

    A virtual spring K and damper B rendered at a sampling period T = 1 / rate through a
    device with physical damping b is passive when ``b > K T / 2 + |B|`` (Colgate & Schenkel
    1997, J. Robotic Systems 14(1): 37-47).  Without it a stiff channel can buzz or push the
    hand out.

    Parameters
    ----------
    stiffness_n_per_m : float
        Virtual stiffness K in N/m (>= 0).
    rate_hz : float
        Rate of the force loop in Hz (> 0).
    device_damping_n_s_per_m : float
        The device's own (physical) damping b in N s/m (>= 0).
    virtual_damping_n_s_per_m : float
        Virtual damping B in N s/m (its magnitude counts).

    Returns
    -------
    ok : bool
        Whether the condition holds (strictly).
    margin : float
        ``b - (K T / 2 + |B|)`` in N s/m; positive when passive.
    message : str
        One line naming the values and, when not passive, what to change.
    """
    k = _finite("stiffness_n_per_m", stiffness_n_per_m, ">= 0")
    rate = _finite("rate_hz", rate_hz, "> 0")
    b_dev = _finite("device_damping_n_s_per_m", device_damping_n_s_per_m, ">= 0")
    b_virt = abs(_finite("virtual_damping_n_s_per_m", virtual_damping_n_s_per_m))
    t_s = 1.0 / rate
    need = k * t_s / 2.0 + b_virt
    margin = b_dev - need
    values = (
        f"device damping {b_dev:g} N s/m vs K T/2 + |B| = {k:g} N/m x {t_s:g} s / 2 + {b_virt:g} N s/m"
        f" = {need:g} N s/m"
    )
    if margin > 0:
        return True, margin, f"channel passive: {values} (margin {margin:g} N s/m)"
    spare = b_dev - b_virt
    if spare > 0:
        fix = (
            f"lower the stiffness below {2.0 * spare / t_s:g} N/m or raise the rate above"
            f" {k / (2.0 * spare):g} Hz"
        )
    else:
        fix = f"lower the virtual damping below {b_dev:g} N s/m"
    fix += f", or add device damping above {need:g} N s/m"
    return False, margin, f"channel not passive: {values}; {fix}"
