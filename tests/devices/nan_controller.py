"""The reference controller whose handle reports a non-finite position (a sensor glitch).

Run as a script: ``python nan_controller.py --nan-after S --manifest M [udp_peer options]``.
Every option but ``--nan-after`` and ``--manifest`` is the reference controller's.  The
simulated handle reports x = NaN for one tick, the first tick with a force rendered at least
S s into a stretch of non-zero force (so: during a trial), then carries on.  It does so again
in the next such stretch unless the session's manifest ``M`` already records a trial dropped
for ``safety``: a glitch can land in a trial that the machine has already lost (this process
starved past motorlab's 50 ms link timeout, and motorlab ignores states once the link is
lost), and then the guard never sees it; the repeated trial gets its own glitch.  The manifest
is replaced atomically after every dropped trial, before the next trial starts, so there is no
race between a safety drop and the next glitch.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from motorlab.devices import udp_peer


def safety_drop_recorded(manifest: Path) -> bool:
    """True once the session's manifest records a trial dropped for ``safety``."""
    try:
        events = json.loads(manifest.read_text(encoding="utf-8"))["events"]
    except FileNotFoundError:
        return False
    return any(e.get("type") == "trial_dropped" and e.get("reason") == "safety" for e in events)


class GlitchingHandle(udp_peer.SimulatedHandle):
    """A :class:`~motorlab.devices.udp_peer.SimulatedHandle` that reads NaN once per stretch of
    non-zero force until the manifest records the safety drop."""

    def __init__(self, nan_after_s: float, manifest: Path, **kwargs) -> None:
        super().__init__(**kwargs)
        self.nan_after_s = nan_after_s
        self.manifest = manifest
        self.glitched = False  # in the current stretch of non-zero force
        self.first_force_s = math.inf  # when that stretch began

    def step(self, dt_s, fx_n, fy_n):
        x, v, y, vy = super().step(dt_s, fx_n, fy_n)
        if fx_n == 0.0:
            # Between trials (motorlab sends zero force and does not read): a newer state
            # would hide a glitch here, so the next stretch of force starts afresh.
            self.first_force_s = math.inf
            self.glitched = False
            return (x, v, y, vy)
        if self.first_force_s == math.inf:
            self.first_force_s = self.t_s
        due = self.t_s >= self.first_force_s + self.nan_after_s
        if due and not self.glitched:
            self.glitched = True
            if not safety_drop_recorded(self.manifest):
                print(f"glitch: x = NaN at t = {self.t_s:.3f} s", flush=True)
                return (math.nan, v, y, vy)
        return (x, v, y, vy)


def main(argv: list[str]) -> int:
    options = {}
    for name in ("--nan-after", "--manifest"):
        i = argv.index(name)
        options[name] = argv[i + 1]
        argv = argv[:i] + argv[i + 2 :]
    nan_after_s = float(options["--nan-after"])
    manifest = Path(options["--manifest"])
    real_run_peer = udp_peer.run_peer

    def run_peer(**kwargs):
        kwargs["handle"] = GlitchingHandle(nan_after_s, manifest)
        return real_run_peer(**kwargs)

    udp_peer.run_peer = run_peer
    return udp_peer.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
