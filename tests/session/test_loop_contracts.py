"""The real-time loop's contracts are declared, not probed: a trial is a ``LoopTrial`` (its
``make_loop`` gives the per-tick work), and a device's optional members are used where its
``Capabilities`` declare them, and only there."""

from __future__ import annotations

import importlib
import inspect
import math
from dataclasses import dataclass, fields

import numpy as np
import pytest
from _hands import ScriptedHand

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.registry import KINDS, capabilities_of
from motorlab.recording.model import empty_samples, empty_timing
from motorlab.session.rtloop import run_paced_trial
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.session.trial import TrialData

#: The device classes, by kind (the vendor adapters import no binding at module level).
CLASSES = {
    "sim:phenomenological": ("motorlab.devices.phenomenological", "PhenomenologicalParticipant"),
    "sim:adaptive": ("motorlab.devices.adaptive", "AdaptiveParticipant"),
    "mouse": ("motorlab.devices.mouse", "MouseDevice"),
    "udp": ("motorlab.devices.udp", "UdpDevice"),
    "forcedimension": ("motorlab.devices.forcedimension", "ForceDimensionDevice"),
    "openhaptics": ("motorlab.devices.openhaptics", "OpenHapticsDevice"),
    "haply": ("motorlab.devices.haply", "HaplyDevice"),
}
#: Capability field -> the member of the device it declares.
MEMBERS = {
    "has_link": "link_lost",
    "has_events": "drain_events",
    "has_stats": "stats",
    "has_truth": "truth",
    "reports_frequency": "frequency_hz",
    "open_loop": "trial_signal",
    "has_practice": "learning_trials_done",
}


def test_every_capability_field_of_a_member_is_listed_here():
    declared = {f.name for f in fields(Capabilities) if f.name.startswith(("has_", "reports_"))}
    assert declared | {"open_loop"} == set(MEMBERS) | {"has_motors"}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("field", sorted(MEMBERS))
def test_a_device_declares_exactly_the_optional_members_it_has(kind, field):
    module, name = CLASSES[kind]
    cls = getattr(importlib.import_module(module), name)
    member = MEMBERS[field]
    # A class member, or an attribute its constructor sets (udp's link_lost).
    has = hasattr(cls, member) or f"self.{member} =" in inspect.getsource(cls)
    assert getattr(capabilities_of(kind), field) == has, (kind, member)


class Counting(ScriptedHand):
    """A hand with every optional member, whose capabilities declare only ``declared``."""

    def __init__(self, **declared) -> None:
        self.capabilities = Capabilities(realtime=False, **declared)
        self.drained = 0

    def read(self, t_s: float) -> HandState:
        return HandState(0.01 * math.sin(t_s), 0.01 * math.cos(t_s))

    link_lost = False
    frequency_hz = 1.25

    def drain_events(self) -> list[dict]:
        self.drained += 1
        return [{"t_s": 0.0, "type": "device_note"}]

    @property
    def stats(self) -> dict:
        return {"commands": 7}

    @property
    def truth(self):
        class Row:
            def as_row(self):
                return {"f_hz": math.nan, "tau": 2.0}

        return Row()


@dataclass(frozen=True)
class HoldTrial:
    """A lab's own trial: no subclass of anything, only the LoopTrial members."""

    run: int = 1
    rate_hz: float = 500.0
    n_ticks: int = 50

    def info(self) -> TrialInfo:
        return TrialInfo(participant="P01", seating="hold", run=self.run, kind="hold",
                         duration_s=self.n_ticks / self.rate_hz, rate_hz=self.rate_hz)  # fmt: skip

    def make_loop(self, device, *, guard, constraint, method):
        return HoldLoop(self, device, guard)


class HoldLoop:
    """Pushes 1 N against the hand, faded in and out by the guard (the TrialLoop members)."""

    done = False

    def __init__(self, spec: HoldTrial, device, guard: SafetyGuard) -> None:
        self.spec, self.device, self.guard = spec, device, guard
        self.samples = empty_samples(spec.n_ticks)
        self.timing = empty_timing(spec.n_ticks)
        self.ticks_done = 0
        self.ring_tail = (0.0,) * 7
        guard.schedule(onset_tick=0, end_tick=spec.n_ticks - 1)

    def tick(self, i: int) -> tuple[float, float]:
        t = i / self.spec.rate_hz
        hand = self.device.read(t)
        fx, fy = self.guard.apply(t, hand.x_m, hand.v_m_s, 1.0)
        self.device.write(fx, fy)
        self.samples["t_s"][i], self.samples["force_cmd_n"][i] = t, fx
        self.ticks_done = i + 1
        return fx, fy

    def ramp_tick(self, i: int) -> tuple[float, float]:
        return self.tick(i)

    def finish(self, *, aborted: bool = False, paced: bool = False) -> TrialData:
        n = self.ticks_done
        return TrialData(self.samples[:n].copy(), self.timing[:n].copy(),
                         [{"t_s": 0.0, "type": "start"}], aborted)  # fmt: skip


def _run(device):
    guard = SafetyGuard(SafetySettings(), 500.0)
    return run_paced_trial(HoldTrial(), device, guard=guard, constraint=None, paced=False)


def test_a_trial_of_its_own_runs_through_its_declared_loop():
    result = _run(Counting())
    f = result.data.samples["force_cmd_n"]
    assert len(f) == 50 and f.max() > 0.1 and f[-1] == 0.0  # faded in and out by the guard
    assert np.abs(np.diff(f)).max() <= SafetySettings().max_force_rate_n_per_s / 500.0 + 1e-12


def test_undeclared_members_are_left_alone():
    device = Counting()
    result = _run(device)
    assert device.drained == 0
    assert "device_stats" not in result.extra and "sim_truth" not in result.extra
    assert [e["type"] for e in result.data.events] == ["start"]


def test_declared_members_are_used():
    device = Counting(has_events=True, has_stats=True, has_truth=True, has_link=True)
    result = _run(device)
    assert device.drained == 1
    assert result.extra["device_stats"] == {"commands": 7}
    assert result.extra["sim_truth"] == {"f_hz": None, "tau": 2.0}  # non-finite as null
    assert "device_note" in [e["type"] for e in result.data.events]
    assert result.stop == ""


def test_a_declared_link_that_drops_stops_the_trial_through_the_ramp():
    device = Counting(has_link=True)
    device.link_lost = True
    result = _run(device)
    assert result.stop == "link_lost"
    assert result.data.samples["force_cmd_n"][-1] == 0.0


@pytest.mark.parametrize("paced", [True, False])
def test_only_a_paced_trial_runs_without_the_cyclic_collector_and_gets_it_back(paced):
    import gc

    seen = []
    guard = SafetyGuard(SafetySettings(), 500.0)
    assert gc.isenabled()
    run_paced_trial(HoldTrial(n_ticks=5), Counting(), guard=guard, constraint=None,
                    paced=paced, on_tick=lambda i, s: seen.append(gc.isenabled()))  # fmt: skip
    assert seen == [not paced] * 5
    assert gc.isenabled()
