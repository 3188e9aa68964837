"""Reaching sessions on the Force Dimension and OpenHaptics adapters, against simulated libraries.

As in ``test_vendor_adapters``: ``motorlab run`` in a child process whose environment finds the
simulated vendor library; its force log (every set-force call as the library received it) is
the evidence of what reached the handle.  The simulated hand rests within the start circle
(a 3 mm, 0.5 Hz wobble), so every reach holds, gets its go cue, times out and ramps down; the
field and the channel push on it meanwhile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.tasks.reaching.engine import channel_force, field_force

from .._cli import motorlab
from .._reaching import ROOT, live_protocol
from .test_vendor_adapters import (
    CASES,
    force_log,
    library,
    manifest,
    tick_rows,
    trials,
    vendor_env,
)

CURL = ROOT / "protocols" / "reaching-curl-channel.yaml"


def protocol(tmp_path: Path, rate: int) -> Path:
    """1 baseline and 3 curl reaches (the second a channel), short times, at ``rate``."""
    channel = {"type": "channel", "positions": [2], "stiffness_n_per_m": 500,
               "damping_n_s_per_m": 5}  # fmt: skip
    timing = {"hold_s": 0.2, "go_delay_s": 0.1, "max_movement_s": 0.5}
    return live_protocol(CURL, tmp_path, [1, 3], timing=timing, catch={0: [], 1: [channel]},
                         rate_hz=rate)  # fmt: skip


def config_with_damping(tmp_path: Path, shipped: str, damping: float) -> Path:
    path = tmp_path / Path(shipped).name
    path.write_text((ROOT / shipped).read_text() + f"damping_n_s_per_m: {damping}\n")
    return path


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CASES))
def test_a_reaching_session_renders_exactly_the_recorded_field_force(
    kind, fd_sdk, openhaptics_lib, tmp_path
):
    lib = library(kind, fd_sdk, openhaptics_lib)
    device, shipped, rate, _ = CASES[kind]
    # 500 N/m at the rate with 5 N s/m of wall damping needs more than 5.5 (500 Hz) or 5.25
    config = config_with_damping(tmp_path, shipped, 6.0)
    log_path = tmp_path / "force.csv"
    amplitude = "0.003,0.0,0.0" if kind == "openhaptics" else "0.0,0.003,0.0"
    done = motorlab(
        "run", protocol(tmp_path, rate), "-p", "P01", "--device", device, "--device-config",
        config, "--data", tmp_path / "study", "--headless",
        env=vendor_env(lib, tmp_path, MLSIM_FORCE_LOG=str(log_path),
                       MLSIM_HAND_AMPLITUDE_M=amplitude),
        timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "channel passive: device damping 6 N s/m" in done.stdout and str(config) in done.stdout
    records = trials(tmp_path / "study")
    assert [r.metadata["rendered"] for r in records] == ["none", "curl", "channel", "curl"]
    mapping = AxisMapping.from_config(load_device_config(config))
    events = manifest(tmp_path / "study")["events"]
    for rec, rows in zip(records, tick_rows(force_log(log_path), records, events), strict=True):
        s, m = rec.samples, rec.metadata
        cmd = np.column_stack([s["force_x_n"], s["force_y_n"]])
        # what the library received is the recorded command, mapped, to 1e-9 N
        expected = np.array([mapping.force(fx, fy) for fx, fy in cmd])
        np.testing.assert_allclose(rows[:, 1:4], expected, rtol=0, atol=1e-9)
        assert rows[:, 4].all()
        moving = s["phase"] == 1
        p = np.column_stack([s["x_m"], s["y_m"]])[moving]
        v = np.column_stack([s["vx_m_s"], s["vy_m_s"]])[moving]
        if m["rendered"] == "curl":
            ref = field_force(m["perturbation"]["B_n_s_per_m"], v)
        elif m["rendered"] == "channel":
            ref = channel_force(p, v, m["start_m"], m["target_m"], 500.0, 5.0)
        else:
            ref = np.zeros_like(p)
        field = np.column_stack([s["field_x_n"], s["field_y_n"]])[moving]
        np.testing.assert_allclose(field, ref, rtol=0, atol=1e-9)
        if m["rendered"] != "none":
            assert np.abs(ref).max() > 0.01  # the wobbling hand was pushed
        # the reach timed out and its force ramped to exactly zero
        assert any(e["type"] == "timeout" for e in rec.events)
        assert (cmd[-1] == 0.0).all() and not rows[-1, 1:4].any()
