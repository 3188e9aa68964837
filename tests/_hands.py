"""A device for tests: override ``read``; everything else does nothing."""

from __future__ import annotations

from motorlab.devices.base import Capabilities


class ScriptedHand:
    """A hand that renders nothing and needs no setup (subclasses define ``read``)."""

    name = "scripted"
    realtime = False
    capabilities = Capabilities(realtime=False)

    def start_trial(self, info) -> None:
        pass

    def write(self, fx: float, fy: float = 0.0) -> None:
        pass

    def end_trial(self) -> None:
        pass

    def close(self) -> None:
        pass
