"""Force Dimension devices (omega, delta, sigma, novint) through ``forcedimension-core``.

Loop-paced: motorlab's loop reads the handle (``dhdGetPosition``, ``dhdGetLinearVelocity``, m and
m/s) and sets the force (``dhdSetForce``) every tick.  The binding finds the vendor's ``libdrd``
through ``FDSDK``; it is imported only when a device is opened, so motorlab runs without it.

Force output is enabled only inside a trial (``start_trial``) and disabled at its end.  Every
vendor call that fails raises :class:`~motorlab.errors.DeviceError` with the SDK's own error text
(the loop then drops the trial and pauses the session; see :mod:`motorlab.session.rtloop`), read
as bytes and decoded leniently: an SDK built for another locale returns texts that are not UTF-8,
and the binding's own ``errorGetLastStr`` then raises ``UnicodeDecodeError``.

The device's firmware watchdog (``dhdSetWatchdog``, multiples of 125 us) is armed at
:data:`WATCHDOG_PERIODS` loop periods when the device opens: if the host stops sending forces (a
vendor call that never returns, a killed process), the firmware disables forces by itself.  It
is the one guard that works when the host's own code is stuck.

Indices: ``dhdOpenID`` takes a C ``char`` and the binding passes a Python int on as such, modulo
256 (``forcedimension:256`` would open device 0); an index the SDK cannot address, or past the
devices connected, is refused before any call.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import math
import os

from motorlab.devices.base import Capabilities, HandState, HeldDevice, TrialInfo
from motorlab.devices.config import AxisMapping, DeviceConfig
from motorlab.errors import DeviceError

KIND = "forcedimension"
EXTRA = 'pip install "motorlab[forcedimension]"'
#: The capabilities of the kind before a configuration names the device's own limit.
CAPABILITIES = Capabilities(realtime=True, has_motors=True, has_stats=True)
#: ``dhdOpenID`` takes the index as a C ``char``: indices 0-127 only.
MAX_DEVICES = 128
#: The firmware watchdog: this many loop periods without a force command disable forces.
WATCHDOG_PERIODS = 5
#: ``dhdSetWatchdog``'s unit (125 us) and its largest value (an unsigned char).
WATCHDOG_UNIT_S = 125e-6
WATCHDOG_MAX_UNITS = 255
#: The loop rate assumed when none is given (the watchdog's period count is per this rate).
DEFAULT_RATE_HZ = 500.0


def watchdog_units(rate_hz: float) -> int:
    """``dhdSetWatchdog``'s value for :data:`WATCHDOG_PERIODS` periods at ``rate_hz`` (1 to 255)."""
    units = round(WATCHDOG_PERIODS / float(rate_hz) / WATCHDOG_UNIT_S)
    return max(1, min(WATCHDOG_MAX_UNITS, units))


def _text(raw) -> str:
    """A text from the SDK (bytes, or None) as str, whatever its encoding."""
    if raw is None:
        return ""
    if isinstance(raw, bytes):
        return raw.decode("utf-8", errors="replace")
    return str(raw)


def binding_status() -> tuple[bool, str]:
    """(True, "") if the binding and ``libdrd`` load here, else (False, why not), without opening."""
    if importlib.util.find_spec("forcedimension_core") is None:
        return False, f"binding missing: {EXTRA}"
    try:
        # The binding writes its own "Could not find libdrd" line on stderr; ours says more.
        with contextlib.redirect_stderr(io.StringIO()):
            import forcedimension_core  # noqa: F401  (loads libdrd)
    except (ImportError, OSError):
        where = os.environ.get("FDSDK")
        found = f"$FDSDK={where}" if where else "FDSDK is not set"
        return False, f"library not found: set FDSDK to the Force Dimension SDK folder ({found})"
    return True, ""


def _import_dhd():
    ok, why = binding_status()
    if not ok:
        raise DeviceError(f"{KIND}: {why}")
    from forcedimension_core import dhd

    return dhd


def connected_count() -> int:
    """The number of devices the SDK sees (0 when none is connected).

    Raises
    ------
    DeviceError
        The SDK reports more devices than it can address (:data:`MAX_DEVICES`): a count it
        cannot mean, so nothing it says about devices is trusted.
    """
    count = int(_import_dhd().getDeviceCount())
    if count > MAX_DEVICES:
        raise DeviceError(
            f"{KIND}: the SDK reports {count} devices, more than it can address "
            f"({MAX_DEVICES}); check the SDK installation"
        )
    return max(0, count)


def _lib():
    """The binding's ctypes library (for the calls whose text the binding decodes strictly)."""
    from forcedimension_core import runtime

    return runtime._libdhd


class ForceDimensionDevice(HeldDevice):
    """One Force Dimension device, mapped onto the task by a :class:`DeviceConfig`.

    Parameters
    ----------
    config : DeviceConfig
        Axis mapping, centre, force sign, the device's continuous-force limit, gravity
        compensation.
    index : int, optional
        Which connected device (``--device forcedimension:INDEX``); the first by default.
    rate_hz : float, optional
        The loop's rate, Hz: the firmware watchdog is armed to :data:`WATCHDOG_PERIODS` of its
        periods (:data:`DEFAULT_RATE_HZ` if not given).
    lock_fd : int, optional
        The device's lock (:func:`motorlab.devices.registry.hold_device`), released by
        :meth:`close`.
    """

    name = KIND

    def __init__(
        self,
        config: DeviceConfig,
        *,
        index: int | None = None,
        rate_hz: float | None = None,
        lock_fd: int | None = None,
    ) -> None:
        self._hold_while_opening(lock_fd, self._open, config, index, rate_hz)

    def _open(self, config: DeviceConfig, index: int | None, rate_hz: float | None) -> None:
        dhd = _import_dhd()
        self._dhd = dhd
        self._lib = _lib()
        self.config = config
        self.mapping = AxisMapping.from_config(config)
        rate = float(rate_hz) if rate_hz and math.isfinite(rate_hz) else DEFAULT_RATE_HZ
        units = watchdog_units(rate)
        count = dhd.getDeviceCount()
        if count <= 0:
            raise DeviceError(f"{KIND}: no device connected ({self._error()})")
        if index is not None and not 0 <= index < min(count, MAX_DEVICES):
            # Never pass it on: the binding would wrap it to another device's index.
            raise DeviceError(
                f"{KIND}: device index {index} is out of range: the SDK sees {count} device(s) "
                f"and addresses indices 0 to {min(count, MAX_DEVICES) - 1}"
            )
        ident = dhd.open() if index is None else dhd.openID(int(index))
        if ident < 0:
            raise DeviceError(f"{KIND}: cannot open device {index or 0}: {self._error()}")
        self.id = ident
        self._closed = False
        self.system_name = _text(self._lib.dhdGetSystemName(ident)) or "?"
        self._force_on = False
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        try:
            self._check(dhd.enableForce(False, ident), "enableForce(False)")
            self._check(
                dhd.setGravityCompensation(bool(config.gravity_compensation), ident),
                "setGravityCompensation",
            )
        except DeviceError:
            self._dhd.close(ident)
            self._closed = True
            raise
        from forcedimension_core.dhd import expert

        self._expert = expert
        # "On compatible devices" only: one without it still runs, and says so (the session's
        # first line and each trial's device_stats).
        armed = expert.setWatchdog(units, ident) >= 0
        self.watchdog_s = units * WATCHDOG_UNIT_S if armed else 0.0
        self.watchdog_note = "" if armed else f"setWatchdog failed: {self._error()}"
        self.capabilities = Capabilities(
            realtime=True,
            has_motors=True,
            has_stats=True,
            max_continuous_force_n=config.max_continuous_force_n,
            watchdog_s=self.watchdog_s,
            watchdog_note=self.watchdog_note,
        )

    def _error(self) -> str:
        # The binding's errorGetLastStr decodes as strict UTF-8: read the bytes ourselves.
        return _text(self._lib.dhdErrorGetLastStr()) or "unknown error"

    def _check(self, code: int, call: str) -> None:
        if code < 0:
            raise DeviceError(f"{KIND}: {call} failed: {self._error()}")

    # -- the Device interface ---------------------------------------------------------------

    def start_trial(self, info: TrialInfo) -> None:
        """Zero the force, then enable force output for the trial."""
        dhd = self._dhd
        self._check(dhd.setForce([0.0, 0.0, 0.0], self.id), "setForce")
        self._check(dhd.enableForce(True, self.id), "enableForce(True)")
        self._force_on = True

    def read(self, t_s: float) -> HandState:
        """The handle's position and velocity, mapped onto the task's x and y."""
        dhd = self._dhd
        if dhd.getPosition(self._p, self.id) < 0:
            raise DeviceError(f"{KIND}: getPosition failed: {self._error()}")
        if dhd.getLinearVelocity(self._v, self.id) < 0:
            raise DeviceError(f"{KIND}: getLinearVelocity failed: {self._error()}")
        return HandState(*self.mapping.hand(self._p, self._v))

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Send the task force, mapped to the device's axes (2 = saturated is a success)."""
        if self._dhd.setForce(self.mapping.force(force_x_n, force_y_n), self.id) < 0:
            raise DeviceError(f"{KIND}: setForce failed: {self._error()}")

    def end_trial(self) -> None:
        """Zero the force and disable force output (best effort after a vendor error)."""
        self._zero()

    def _zero(self) -> None:
        if self._closed:
            return
        dhd = self._dhd
        dhd.setForce([0.0, 0.0, 0.0], self.id)
        dhd.enableForce(False, self.id)
        self._force_on = False

    def close(self) -> None:
        """Zero and disable force, disarm the watchdog, close the device (safe to call twice)."""
        if self._closed:
            return
        self._zero()
        self._expert.setWatchdog(0, self.id)
        self._dhd.close(self.id)
        self._closed = True
        self._release()

    @property
    def stats(self) -> dict:
        stats = {"system_name": self.system_name, "device_id": self.id,
                 "watchdog_s": self.watchdog_s}  # fmt: skip
        if self.watchdog_note:
            stats["watchdog_note"] = self.watchdog_note
        return stats


def parse_index(spec: str) -> int | None:
    """``forcedimension`` -> None; ``forcedimension:2`` -> 2."""
    _, _, rest = spec.partition(":")
    if not rest:
        return None
    if not (rest.isascii() and rest.isdigit()):
        raise DeviceError(f"device {spec!r}: expected forcedimension or forcedimension:INDEX")
    if len(rest) > 3 or int(rest) >= MAX_DEVICES:
        raise DeviceError(
            f"device {spec!r}: expected an index from 0 to {MAX_DEVICES - 1} (the SDK addresses "
            f"at most {MAX_DEVICES} devices), found {rest}"
        )
    return int(rest)
