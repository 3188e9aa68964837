"""``motorlab run`` of a tracking protocol with a system plant on devices with motors: udp with
the reference peer, and the Force Dimension and OpenHaptics adapters against the simulated
vendor libraries (``tests/devices/vendor``).

The evidence is what the files record and what reached the handle: the force the plant asks
for equals the resonance engine run on the recorded hand motion (to 1e-9 N), the commanded
force is it through the guard (faded in from zero, out to exactly zero, and slewed where the
request moves faster than the step bound: the guard replayed on the recorded inputs gives every
command to the bit), the cursor is the engine's x2, and (vendor libraries) the library received
the recorded command.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.engine import VirtualSystem
from motorlab.engine.simulate import simulate
from motorlab.recording import StudyLayout, read_trial

from ..._cli import motorlab
from ...cli.test_run_cli import free_port
from ...devices.realtime_peer import raised_priority
from ...devices.test_vendor_adapters import (
    CASES,
    force_log,
    library,
    manifest,
    tick_rows,
    vendor_env,
)
from .test_live import DOC

ROOT = Path(__file__).resolve().parents[3]

SYSTEM = "{kind: system, m: 0.8, b: 7.2, k: 64.0, G: 1.0}"


#: Limits under which the guard slews the plant's force (a step bound of 0.01 N a tick at
#: 500 Hz, the least the protocol allows under a 0.5 N limit), the path a loaded host takes
#: when the peer's hand jumps.  The udp test's peer shakes the hand by 2 mm at 3 Hz, well above
#: the system's resonance (1.4 Hz): the plant's force, at most about 0.4 N, then changes by up
#: to 0.02-0.03 N a tick, past the bound on about a sixth of the trial's values (259 of 1,500)
#: however quiet the host.  (Before: 20 mm at 0.7 Hz moved it by at most 0.009-0.016 N a tick,
#: past the bound on 0-2 of 3,000 values, and a quiet run slewed none and failed the test.)
TIGHT = "safety: {force_limit_n: 0.5, watchdog_period_s: 1.0, max_force_rate_n_per_s: 5.0}"


def _protocol(tmp_path: Path, rate: int, safety: str | None = None) -> Path:
    path = tmp_path / "live-system.yaml"
    text = DOC.format(plant=SYSTEM, rate=rate)
    if safety is not None:
        (line,) = [x for x in text.splitlines() if x.startswith("safety:")]
        text = text.replace(line, safety)
    path.write_text(text)
    return path


def _check_records(study: Path, device: str, protocol: Path, device_limit_n: float = math.inf):
    records = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]
    assert [r.metadata["plant"]["kind"] for r in records] == ["direct", "system"]
    slewed = []
    for rec in records:
        s, m = rec.samples, rec.metadata
        assert m["device"] == device
        render = np.column_stack([s["render_x_n"], s["render_y_n"]])
        cmd = np.column_stack([s["force_x_n"], s["force_y_n"]])
        if m["plant"]["kind"] == "direct":
            assert not render.any() and not cmd.any()
            continue
        p = m["plant"]
        system = VirtualSystem(p["m"], p["b"], p["k"], p["G"])
        for axis, col in (("x", 0), ("y", 1)):
            # the engine at rest on the hand's first reading (x2 = G x1, v2 = G v1); the
            # trial's tick 0 is its first step
            x1 = np.r_[s[f"hand_{axis}_m"][0], s[f"hand_{axis}_m"]]
            v1 = np.r_[s[f"hand_v{axis}_m_s"][0], s[f"hand_v{axis}_m_s"]]
            sim = simulate(system, x1, v1, m["rate_hz"], x2_0=system.G * x1[0],
                           v2_0=system.G * v1[0])  # fmt: skip
            np.testing.assert_allclose(render[:, col], sim.force[1:], rtol=0, atol=1e-9)
            np.testing.assert_allclose(s[f"cursor_{axis}_m"], sim.x2[1:], rtol=0, atol=1e-12)
        assert np.abs(render).max() > 0.01  # the moving hand felt the system
        # The command is the plant's force through the guard: the envelope, and where the
        # request moved faster than the guard's step bound allows (a hand that jumped while a
        # loaded host held the peer back), its slew.  The guard replayed on the recorded
        # inputs gives every command to the bit.
        np.testing.assert_array_equal(cmd, _guarded(s, m["rate_hz"], protocol, device_limit_n))
        slewed.append(not np.allclose(cmd, render * s["envelope"][:, None], rtol=0, atol=1e-12))
        assert s["envelope"][0] == 0.0 and (cmd[-1] == 0.0).all()
    return records, slewed


def _guarded(samples, rate_hz: float, protocol: Path, device_limit_n: float) -> np.ndarray:
    """The guard of a live tracking trial (the protocol's limits with the lower of its force
    limit and the device's, declared over the whole trial) run tick by tick on the recorded
    hand and plant force."""
    from types import SimpleNamespace

    from motorlab.session.rtloop import loop_guard
    from motorlab.tasks import loads_protocol

    safety = loads_protocol(protocol.read_text(), filename=protocol.name).safety
    device = SimpleNamespace(capabilities=SimpleNamespace(max_continuous_force_n=device_limit_n))
    guard = loop_guard(safety, rate_hz, device)
    guard.reset()
    guard.schedule(onset_tick=0, end_tick=len(samples) - 1)
    s = samples
    return np.array([
        guard.apply(s["t_s"][i], s["hand_x_m"][i], s["hand_vx_m_s"][i], s["render_x_n"][i],
                    s["render_y_n"][i], y_m=s["hand_y_m"][i], vy_m_s=s["hand_vy_m_s"][i])
        for i in range(len(s))
    ])  # fmt: skip


def test_a_udp_system_session_renders_the_engine_force(tmp_path):
    port = free_port()
    env = {**os.environ, "MOTORLAB_UDP_TOKEN": "0x00c0ffee12345678", "SDL_VIDEODRIVER": "dummy"}
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate", "500",
         "--quiet", "--amplitude", "0.002", "--frequency", "3.0"],
        env=env, preexec_fn=raised_priority,  # keeps its rate beside a loaded machine's work
    )  # fmt: skip
    study = tmp_path / "study"
    device = f"udp:127.0.0.1:{port}"
    try:
        protocol = _protocol(tmp_path, 500, TIGHT)
        out = motorlab("run", protocol, "-p", "P01", "--device", device,
                       "--data", study, "--headless", env=env, timeout=240)  # fmt: skip
    finally:
        peer.kill()
        peer.wait()
    assert out.returncode == 0, out.stderr
    assert "session complete: 2 trials" in out.stdout, out.stdout
    _, slewed = _check_records(study, device, protocol)
    assert slewed == [True]  # the guard's slew, not only its envelope, was on this path


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_vendor_system_session_sends_the_recorded_force(kind, fd_sdk, openhaptics_lib,
                                                          tmp_path):  # fmt: skip
    lib = library(kind, fd_sdk, openhaptics_lib)
    device, shipped, rate, _ = CASES[kind]
    log_path = tmp_path / "force.csv"
    amplitude = "0.02,0.0,0.0" if kind == "openhaptics" else "0.0,0.02,0.0"
    study = tmp_path / "study"
    protocol = _protocol(tmp_path, rate)
    done = motorlab(
        "run", protocol, "-p", "P01", "--device", device, "--device-config",
        ROOT / shipped, "--data", study, "--headless",
        env=vendor_env(lib, tmp_path, MLSIM_FORCE_LOG=str(log_path),
                       MLSIM_HAND_AMPLITUDE_M=amplitude),
        timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    config = load_device_config(ROOT / shipped)
    records, _ = _check_records(study, device, protocol, config.max_continuous_force_n)
    mapping = AxisMapping.from_config(config)
    events = manifest(study)["events"]
    for rec, rows in zip(records, tick_rows(force_log(log_path), records, events), strict=True):
        cmd = np.column_stack([rec.samples["force_x_n"], rec.samples["force_y_n"]])
        expected = np.array([mapping.force(fx, fy) for fx, fy in cmd])
        np.testing.assert_allclose(rows[:, 1:4], expected, rtol=0, atol=1e-9)
