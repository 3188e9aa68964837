"""Force Dimension devices (omega, delta, sigma, novint) through ``forcedimension-core``.

Loop-paced: motorlab's loop reads the handle (``dhdGetPosition``, ``dhdGetLinearVelocity``, m and
m/s) and sets the force (``dhdSetForce``) every tick.  The binding finds the vendor's ``libdrd``
through ``FDSDK``; it is imported only when a device is opened, so motorlab runs without it.

Force output is enabled only inside a trial (``start_trial``) and disabled at its end.  Every
vendor call that fails raises :class:`~motorlab.errors.DeviceError` with the SDK's own error text
(the loop then drops the trial and pauses the session; see :mod:`motorlab.session.rtloop`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.config import AxisMapping, DeviceConfig
from motorlab.errors import DeviceError

KIND = "forcedimension"
EXTRA = 'pip install "motorlab[forcedimension]"'
#: The capabilities of the kind before a configuration names the device's own limit.
CAPABILITIES = Capabilities(realtime=True, has_motors=True)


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
    """The number of devices the SDK sees (0 when none is connected)."""
    return max(0, int(_import_dhd().getDeviceCount()))


class ForceDimensionDevice:
    """One Force Dimension device, mapped onto the task by a :class:`DeviceConfig`.

    Parameters
    ----------
    config : DeviceConfig
        Axis mapping, centre, force sign, the device's continuous-force limit, gravity
        compensation.
    index : int, optional
        Which connected device (``--device forcedimension:INDEX``); the first by default.
    """

    name = KIND

    def __init__(self, config: DeviceConfig, *, index: int | None = None) -> None:
        dhd = _import_dhd()
        self._dhd = dhd
        self.config = config
        self.mapping = AxisMapping.from_config(config)
        self.capabilities = Capabilities(
            realtime=True, has_motors=True, max_continuous_force_n=config.max_continuous_force_n
        )
        count = dhd.getDeviceCount()
        if count <= 0:
            raise DeviceError(f"{KIND}: no device connected ({self._error()})")
        ident = dhd.open() if index is None else dhd.openID(int(index))
        if ident < 0:
            raise DeviceError(f"{KIND}: cannot open device {index or 0}: {self._error()}")
        self.id = ident
        self.system_name = dhd.getSystemName(ident) or "?"
        self._force_on = False
        self._closed = False
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._check(dhd.enableForce(False, ident), "enableForce(False)")
        self._check(
            dhd.setGravityCompensation(bool(config.gravity_compensation), ident),
            "setGravityCompensation",
        )

    def _error(self) -> str:
        return self._dhd.errorGetLastStr() or "unknown error"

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
        """Zero and disable force, close the device (safe to call twice)."""
        if self._closed:
            return
        self._zero()
        self._dhd.close(self.id)
        self._closed = True

    @property
    def stats(self) -> dict:
        return {"system_name": self.system_name, "device_id": self.id}


def parse_index(spec: str) -> int | None:
    """``forcedimension`` -> None; ``forcedimension:2`` -> 2."""
    _, _, rest = spec.partition(":")
    if not rest:
        return None
    if not rest.isdigit():
        raise DeviceError(f"device {spec!r}: expected forcedimension or forcedimension:INDEX")
    return int(rest)
