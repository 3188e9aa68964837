"""The reference controller whose handle reports a non-finite position once (a sensor glitch).

Run as a script: ``python nan_controller.py --nan-after S [udp_peer options]``.  Every option
but ``--nan-after`` is the reference controller's; the simulated
handle reports x = NaN for one tick, the first tick with a force rendered at least S s after
the first non-zero force (so: during a trial), then carries on.
"""

from __future__ import annotations

import math
import sys

from motorlab.devices import udp_peer


class GlitchingHandle(udp_peer.SimulatedHandle):
    """A :class:`~motorlab.devices.udp_peer.SimulatedHandle` that reads NaN once."""

    def __init__(self, nan_after_s: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.nan_after_s = nan_after_s
        self.glitched = False
        self.first_force_s = math.inf

    def step(self, dt_s, fx_n, fy_n):
        x, v, y, vy = super().step(dt_s, fx_n, fy_n)
        if fx_n != 0.0 and self.first_force_s == math.inf:
            self.first_force_s = self.t_s
        # Only while a force is rendered, i.e. during a trial: between trials motorlab does not
        # read, and a newer state would hide the glitch.
        due = self.t_s >= self.first_force_s + self.nan_after_s
        if not self.glitched and due and fx_n != 0.0:
            self.glitched = True
            return (math.nan, v, y, vy)
        return (x, v, y, vy)


def main(argv: list[str]) -> int:
    i = argv.index("--nan-after")
    nan_after_s = float(argv[i + 1])
    rest = argv[:i] + argv[i + 2 :]
    real_run_peer = udp_peer.run_peer

    def run_peer(**kwargs):
        kwargs["handle"] = GlitchingHandle(nan_after_s)
        return real_run_peer(**kwargs)

    udp_peer.run_peer = run_peer
    return udp_peer.main(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
