"""The pygame pointer as the hand: visual-only pilots, no force.

The pointer's horizontal position in the participant's window, centred and divided by the
display's ``pixels_per_m``, is the hand position x1 (for a planar task, ``planar=True``, its
vertical position, upwards positive, is y too); the velocity is its finite difference
between reads (optionally low-passed, since the pointer moves in steps at the display's event
rate while the loop reads it at the haptic rate).  ``write`` renders nothing: it only remembers
the requested force so that it can be logged.

The pointer belongs to the window, so this device must be read in the process that owns the
:class:`motorlab.session.display.Display`.
"""

from __future__ import annotations

import math
import os

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.errors import DeviceError

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


class MouseDevice:
    """Hand position from the mouse pointer (x only, y and vy zero; or x and y when planar).

    Parameters
    ----------
    settings : object
        The display settings: ``width_px`` and ``pixels_per_m`` are used (any object with
        those attributes).
    velocity_filter_s : float
        Time constant of a first-order low-pass on the finite-difference velocity, s; 0 gives
        the raw finite difference.
    pump_events : bool
        Let SDL process pending window events on each read so the pointer position is current.
    planar : bool
        Report the pointer's vertical position as y (0 at the window's centre, up positive;
        ``height_px`` is then needed too), for the reaching task.
    """

    name = "mouse"
    capabilities = Capabilities(realtime=True, needs_window=True)

    def __init__(
        self,
        settings: object,
        *,
        velocity_filter_s: float = 0.02,
        pump_events: bool = True,
        planar: bool = False,
    ) -> None:
        import pygame  # imported here so that importing motorlab.devices needs no pygame

        self._pygame = pygame
        try:
            self.width_px = int(settings.width_px)
            self.pixels_per_m = float(settings.pixels_per_m)
            self.height_px = int(settings.height_px) if planar else 0
        except (AttributeError, TypeError, ValueError) as exc:
            needs = "width_px, height_px" if planar else "width_px"
            raise DeviceError(
                f"mouse device: expected display settings with {needs} and pixels_per_m, "
                f"found {settings!r}"
            ) from exc
        if not (self.pixels_per_m > 0 and math.isfinite(self.pixels_per_m)):
            raise DeviceError(
                f"mouse device: pixels_per_m must be positive, found {self.pixels_per_m}"
            )
        if velocity_filter_s < 0:
            raise DeviceError(
                f"mouse device: velocity_filter_s must be >= 0, found {velocity_filter_s}"
            )
        self.velocity_filter_s = float(velocity_filter_s)
        self.pump_events = pump_events
        self.planar = bool(planar)
        self.requested_fx_n = 0.0
        self.requested_fy_n = 0.0
        self._reset()

    def _reset(self) -> None:
        self._t_prev = math.nan
        self._x_prev = math.nan
        self._y_prev = math.nan
        self._v = 0.0
        self._vy = 0.0

    def position_m(self) -> float:
        """The pointer's x as a hand position, m (0 at the window's centre, right positive)."""
        px = self._pygame.mouse.get_pos()[0]
        return (px - self.width_px / 2.0) / self.pixels_per_m

    def plane_position_m(self) -> tuple[float, float]:
        """The pointer as (x, y) in the plane, m: 0 at the window's centre, right and up positive."""
        px, py = self._pygame.mouse.get_pos()
        ppm = self.pixels_per_m
        return (px - self.width_px / 2.0) / ppm, (self.height_px / 2.0 - py) / ppm

    def start_trial(self, info: TrialInfo) -> None:
        """Check that a window exists and restart the velocity estimate."""
        if not self._pygame.display.get_init() or self._pygame.display.get_surface() is None:
            raise DeviceError(
                "mouse device: expected an open participant window (the pointer lives in it), "
                "found none; open the Display first"
            )
        self._reset()

    def read(self, t_s: float) -> HandState:
        """Pointer position (m) and its finite-difference velocity (m/s) at time ``t_s``."""
        if self.pump_events:
            self._pygame.event.pump()
        x, y = self.plane_position_m() if self.planar else (self.position_m(), 0.0)
        dt = t_s - self._t_prev
        if dt > 0.0:  # False on the first read (NaN) and for repeated times
            self._v = self._filtered(self._v, (x - self._x_prev) / dt, dt)
            self._vy = self._filtered(self._vy, (y - self._y_prev) / dt, dt)
            self._t_prev = t_s
            self._x_prev = x
            self._y_prev = y
        elif self._t_prev != self._t_prev:
            self._t_prev = t_s
            self._x_prev = x
            self._y_prev = y
        return HandState(x, self._v, y, self._vy)

    def _filtered(self, v: float, v_raw: float, dt: float) -> float:
        tau = self.velocity_filter_s
        return v_raw if tau == 0.0 else v + (v_raw - v) * (dt / (tau + dt))

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Render nothing; remember the requested force for the log."""
        self.requested_fx_n = force_x_n
        self.requested_fy_n = force_y_n

    def end_trial(self) -> None:
        """Nothing to release between trials."""

    def close(self) -> None:
        """Nothing to release (the window belongs to the Display)."""
