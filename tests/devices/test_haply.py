"""The Haply Inverse3 adapter against a stand-in Inverse Service (tests/devices/haply_service.py).

Whole sessions run ``motorlab run --device haply@URL`` in a child process; the stand-in runs in
this process and is the evidence: every force it received, every state it replied.  The fields
the stand-in takes from Haply's documentation and the ones it guesses are listed in its
docstring.

The adapter waits at most 3 periods for a reply by default; this shared test machine is often
slower than that (the round trip's p99 is several ms under load, and at a load of 12-24 the
stand-in, a thread of this process, went unscheduled for more than 0.25 s), so the sessions
set ``MOTORLAB_HAPLY_REPLY_WAIT_S`` to the protocol's watchdog period, the longest a protocol
allows (1 s): what is tested there is the exchange, not this machine's scheduling.  A trial
this machine still stalls is dropped and run again, as a lab's would be; the sessions that
must complete check every trial they recorded.  The default wait itself is tested in this
process, against a reply the stand-in sends late.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("websockets")

from motorlab.devices.base import TrialInfo
from motorlab.devices.config import AxisMapping, load_device_config
from motorlab.errors import DeviceError

from .._cli import motorlab
from .._waiting import wait_for
from .haply_service import HaplyService
from .realtime_peer import raised_priority
from .test_vendor_adapters import HIDE_BINDINGS, manifest, trials, trials_written, write_protocol

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "devices/inverse3.yaml"
#: The protocol's watchdog period (tests/devices/test_vendor_adapters.py PROTOCOL; the
#: longest a protocol allows), s: the sessions' reply wait too.
WATCHDOG_S = 1.0
#: The child sessions' bound on opening (the connection and the inventory; 2 s by default):
#: the stand-in runs in this test process, which a loaded machine can leave unscheduled for
#: longer than that (``-n 2`` at a load of 20-30: 7 of 8 sessions never opened).  A bound
#: against a hang, not a timing claim; the default's own refusal is tested below.
CONNECT_ENV = {"MOTORLAB_HAPLY_CONNECT_TIMEOUT_S": "60"}
#: A bound on a whole session against a hang, s: at a load of 25-30 on two cores a 7.5 s
#: session with its stalled trials run again took more than 240 s.
SESSION_TIMEOUT_S = 900


def config():
    return load_device_config(SHIPPED, kind="haply")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_session(
    service,
    tmp_path,
    rate,
    *,
    wait_s=WATCHDOG_S,
    device=None,
    cfg=SHIPPED,
    trial_s=2.5,
    learning=1,
):
    study = tmp_path / "study"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy",
           "HOME": str(tmp_path)}  # fmt: skip
    env.pop("MOTORLAB_HAPLY_REPLY_WAIT_S", None)
    env.update(CONNECT_ENV)
    if wait_s is not None:
        env["MOTORLAB_HAPLY_REPLY_WAIT_S"] = str(wait_s)
    done = motorlab(
        "run", write_protocol(tmp_path, rate, trial_s=trial_s, watchdog_s=WATCHDOG_S,
                              learning=learning), "-p", "P01",
        "-s", "A", "--device",
        device or f"haply@{service.url}", "--device-config", cfg, "--data", study, "--headless",
        env=env, timeout=SESSION_TIMEOUT_S,
    )  # fmt: skip
    return done, study


def stalls(study, *, but: str = "") -> list[dict]:
    """The trials the session dropped, but those whose error says ``but``; each must be a stall
    of this machine (no reply within the wait: the stand-in or the session went unscheduled),
    never another device error."""
    dropped = [e for e in manifest(study)["events"] if e["type"] == "trial_dropped"]
    dropped = [e for e in dropped if not (but and but in e.get("error", ""))]
    for e in dropped:
        assert e["reason"] == "watchdog" or "no state reply" in e.get("error", ""), e
    return dropped


def trial_rows(service, records, mapping) -> list[tuple[int, int, np.ndarray]]:
    """(connection, index of the trial's first message, its tick forces) per recorded trial:
    where the service received exactly the trial's recorded commands, mapped, to 1e-9 N, one
    per tick, between start_trial's zero and end_trial's zero.

    Found by value, so a trial the machine stalled (dropped, then run again) sits between them.
    """
    rows = {c: np.array(service.force_rows(c)) for c in range(1, service.connections + 1)}
    out = []
    for rec in records:
        s = rec.samples
        expected = np.array([mapping.force(fx, fy)
                             for fx, fy in zip(s["force_cmd_n"], s["force_y_n"], strict=True)])  # fmt: skip
        n = len(expected)
        j = int(np.argmax(np.abs(expected).sum(axis=1)))  # the tick that pushed hardest
        found = []
        for c, got in rows.items():
            for p in np.flatnonzero(np.abs(got - expected[j]).max(axis=1) <= 1e-9):
                k = p - j - 1
                if (k >= 0 and k + n + 1 < len(got) and not got[k].any()
                        and not got[k + n + 1].any()
                        and np.abs(got[k + 1 : k + 1 + n] - expected).max() <= 1e-9):  # fmt: skip
                    found.append((c, int(k), got[k + 1 : k + 1 + n]))
        assert len(found) == 1, f"run {rec.metadata['run']}: its commands reached the service " \
            f"{len(found)} times, expected once"  # fmt: skip
        out.append(found[0])
    return out


def clean_rows(rows: list, records) -> None:
    """A session nothing dropped: the handshake's zero, per trial start_trial's zero, one
    command per tick, end_trial's zero, and closing's last zero; nothing else."""
    k = 1
    assert rows[0] == (0.0, 0.0, 0.0)
    for rec in records:
        n = rec.n_ticks
        assert rows[k] == (0.0, 0.0, 0.0) and rows[k + n + 1] == (0.0, 0.0, 0.0)
        k += n + 2
    assert rows[k:] == [(0.0, 0.0, 0.0)]


# -- whole sessions -------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("rate", [500, 1000])
def test_a_session_renders_exactly_the_recorded_force_and_records_the_handle(rate, tmp_path):
    with HaplyService() as service:
        # a 10.2 s session (three trials of 3.4 s), every tick of it compared
        done, study = run_session(service, tmp_path, rate, trial_s=3.4)
    assert done.returncode == 0, done.stderr
    records = trials(study)
    assert [r.metadata["kind"] for r in records] == ["learning", "catch", "catch"]
    assert sum(r.n_ticks for r in records) == round(10.2 * rate)
    dropped = stalls(study)
    # one reply each; but a connection the adapter gave up after a stall (it reconnects) may
    # lose the reply the stand-in was still sending
    lost = service.messages - service.replies
    assert lost == 0 or (dropped and 0 < lost <= service.connections - 1), lost
    assert service.profiles[0] == "motorlab" and set(service.profiles) == {"motorlab"}
    assert service.configures[0] == {"damping": {"scalar": 0.0}}  # the service adds none
    if not dropped:
        assert service.connections == 1
        clean_rows(service.force_rows(1), records)
    cfg = config()
    mapping = AxisMapping.from_config(cfg)
    # what the service received is each trial's recorded command, mapped, to 1e-9 N
    for rec, (c, k, forces) in zip(records, trial_rows(service, records, mapping), strict=True):
        s = rec.samples
        replied = service.replied(c)
        # capped by the lower of the protocol's 10 N and the device's 3 N
        assert rec.metadata["force_limit_n"] == min(10.0, cfg.max_continuous_force_n)
        assert np.hypot(s["force_cmd_n"], s["force_y_n"]).max() <= cfg.max_continuous_force_n
        assert np.abs(forces).max() > 0.05  # the task pushed the handle
        # tick i reads the reply to message k + i (start_trial's zero, then tick i-1's command)
        hand = np.array([mapping.hand(*replied[k + i]) for i in range(rec.n_ticks)])
        np.testing.assert_array_equal(s["x1_m"], hand[:, 0])
        np.testing.assert_array_equal(s["v1_m_s"], hand[:, 1])
        np.testing.assert_array_equal(s["y_m"], hand[:, 2])
        # the handle moved: the scripted 30 mm, 0.5 Hz hand on cursor x, and the task's force
        assert np.ptp(s["x1_m"]) > 0.01
        assert rec.metadata["loop"]["nominal_period_s"] == 1 / rate
        stats = rec.metadata["device_stats"]
        assert stats["device_id"] == "049D"
        assert dropped or stats["late_replies"] == 0
        assert stats["gravity_compensation"]["enabled"] is True


#: The trials of the sessions with a scripted fault, s: the fault's trial, 1 s into its force
#: (the stand-in's ``fault_after_s``), and the ones run after it.
FAULT_TRIAL_S = 1.5


def ramp_ticks(rate: float) -> int:
    return int(np.ceil(0.05 * rate))  # the guard's default ramp_down_s


#: The faults one session carries in turn, one per run, each armed once the run before it was
#: written (so that a fault's drop never follows another's: three in a row end a session).
#: "leave" is for good (the device never comes back, three drops end the session): it has a
#: session of its own.
IN_TURN = ("never", "malformed", "nan", "late")
#: What the dropped trial's error says, by fault.
FAULT_WORDS = {"leave": "left the service's inventory", "never": "no state reply",
               "malformed": "malformed reply", "nan": "non-finite", "late": "no state reply"}  # fmt: skip


@pytest.fixture(scope="module")
def faulted(tmp_path_factory):
    """``faulted(script)``: (completed process, study, service) of one 1 kHz session whose
    service fires the faults of ``script`` in turn, the k-th in run k + 1; run once a module
    (per worker) for each script, and shared by the tests of its faults.

    A wait this machine's load cannot exceed, so the scripted fault is the one that ends the
    trial; the late reply comes two such waits late.  Before, the late reply (5 ms) ran
    against the default wait (3 ms): on a loaded machine every reply could be later than
    that, and three trials were dropped in their first ticks, before any force was commanded:
    there was no ramp to check (the default wait is tested in this process, below).

    Each fault comes 1 s into its trial's force (the stand-in's clock, never ahead of the
    trial's ticks): 1.5 s trials hold it.  The 10.2 s sessions above keep the acceptance's
    length.
    """
    runs = {}

    def run(script: tuple[str, ...]):
        if script not in runs:
            tmp_path = tmp_path_factory.mktemp("faults")
            study = tmp_path / "study"
            with HaplyService(fault=script, late_s=2 * WATCHDOG_S,
                              armed=lambda k: trials_written(study) >= k) as service:  # fmt: skip
                # the protocol's four runs or more: one per fault, two catch trials last
                done, _ = run_session(service, tmp_path, 1000, trial_s=FAULT_TRIAL_S,
                                      learning=max(1, len(script) - 2))  # fmt: skip
            runs[script] = (done, study, service)
        return runs[script]

    return run


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["leave", *IN_TURN])
def test_a_fault_ends_the_trial_through_the_force_ramp_and_pauses(fault, faulted):
    rate = 1000
    script = IN_TURN if fault in IN_TURN else (fault,)
    done, study, service = faulted(script)
    assert done.returncode in (0, 1), done.stderr  # 1: three dropped in a row end it
    k = script.index(fault)
    # the faults before it fired, each in its own run, and then this one
    assert [f[0] for f in service.fired[: k + 1]] == list(script[: k + 1]), service.fired
    _, start, connection = service.fired[k]  # start: the command whose reply was the fault
    # the fault's run is the (k + 1)-th: it was dropped there, once, for the fault (a try
    # the machine stalled before the fault came may be dropped before it)
    events = manifest(study)["events"]
    tries = [e for e in events if e["type"] == "trial_dropped" and e["run"] == k + 1]
    mine = [e for e in tries if FAULT_WORDS[fault] in e.get("error", "")]
    assert mine and mine[0]["reason"] == "device_error", tries
    rows = np.array(service.force_rows(connection))
    n = ramp_ticks(rate)
    before = rows[start]
    assert np.linalg.norm(before) > 0.01  # the handle was being pushed
    i = np.arange(n + 1)[:, None]
    # what the service received after the fault is the guard's ramp to exactly zero, then zero
    np.testing.assert_allclose(rows[start : start + n + 1], before * (1 - i / n), rtol=0,
                               atol=1e-9)  # fmt: skip
    assert not rows[start + n : start + n + 2].any()


@pytest.mark.slow
def test_a_service_restart_drops_the_trial_and_the_next_trial_reconnects(tmp_path):
    with HaplyService(fault="restart") as service:
        done, study = run_session(service, tmp_path, 500, trial_s=FAULT_TRIAL_S)
    assert done.returncode == 0, done.stderr
    dropped = [e for e in manifest(study)["events"] if e["type"] == "trial_dropped"]
    restart = [e for e in dropped if "closed the connection" in e.get("error", "")]
    assert len(restart) == 1 and restart[0]["reason"] == "device_error", dropped
    stalled = stalls(study, but="closed the connection")  # any other drop: a stall, run again
    # the restarted service lost the old connection, and with it the force (a device the
    # service no longer commands goes idle): nothing reached it after the fault
    assert service.fault_connection == 1
    assert len(service.force_rows(1)) == service.fault_index + 1
    # the next trial opened a new session, checked again (a stall's drop may open another)
    assert service.connections == 2 or (stalled and service.connections > 2)
    assert [r.metadata["kind"] for r in trials(study)] == ["learning", "catch", "catch"]


# -- refusals, one line each ----------------------------------------------------------------


def test_without_the_service_the_run_exits_2_naming_what_to_start(tmp_path):
    done, study = run_session(None, tmp_path, 500, device=f"haply@ws://127.0.0.1:{free_port()}")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "Inverse Service does not answer" in lines[0] and "start the Haply Inverse" in lines[0]
    assert not (study / "sub-P01").exists()  # a failed start leaves nothing


def test_without_websockets_the_run_exits_2_naming_the_extra(tmp_path):
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(HIDE_BINDINGS.replace("'pyOpenHaptics'",
                                                                  "'pyOpenHaptics', 'websockets'"))  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(block), "SDL_VIDEODRIVER": "dummy"}
    done = motorlab(
        "run", write_protocol(tmp_path, 500), "-p", "P01", "-s", "A", "--device", "haply",
        "--device-config", SHIPPED, "--data", tmp_path / "study", "--headless", env=env,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "motorlab[haply]"' in lines[0], done.stderr


def test_devices_reports_whether_the_service_answers(tmp_path):
    env = {**os.environ, "HOME": str(tmp_path), **CONNECT_ENV}
    with HaplyService(device_ids=("049D", "04BA")) as service:
        done = motorlab("devices", env={**env, "MOTORLAB_HAPLY_URL": service.url}, timeout=60)
        assert service.messages == 0  # the probe reads the inventory, drives nothing
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if x.split()[1] == "haply")
    assert line.split()[0] == "ok" and "049D, 04BA" in line
    url = f"ws://127.0.0.1:{free_port()}"
    done = motorlab("devices", env={**env, "MOTORLAB_HAPLY_URL": url}, timeout=60)
    line = next(x for x in done.stdout.splitlines() if x.split()[1] == "haply")
    assert line.split()[0] == "no" and "does not answer" in line and "start the" in line


# -- the adapter in this process --------------------------------------------------------------


def open_device(service, **kw):
    from motorlab.devices.haply import HaplyDevice

    return HaplyDevice(kw.pop("cfg", None) or config(), rate_hz=1000, url=service.url, **kw)


INFO = TrialInfo("P01", "A", 1, "learning", 1.0, 1000.0)


def test_one_command_and_one_reply_per_tick():
    with HaplyService() as service:
        device = open_device(service, reply_wait_s=WATCHDOG_S)
        device.start_trial(INFO)
        for i in range(50):
            device.read(i / 1000)
            device.write(0.5, -0.25)
        device.end_trial()
        device.close()
        device.close()  # twice is safe
    assert service.messages == service.replies == 1 + 1 + 50 + 1 + 1
    mapping = AxisMapping.from_config(config())
    assert service.force_rows()[2] == tuple(mapping.force(0.5, -0.25))


def test_a_device_is_chosen_by_id_from_the_inventory():
    with HaplyService(device_ids=("049D", "04BA")) as service:
        with pytest.raises(DeviceError, match=r"lists 2 Inverse3 \(049D, 04BA\).*haply:ID"):
            open_device(service)
        with pytest.raises(DeviceError, match=r"no Inverse3 '0000'.*049D, 04BA"):
            open_device(service, device_id="0000")
        device = open_device(service, device_id="04BA", reply_wait_s=WATCHDOG_S)
        device.start_trial(INFO)
        device.read(0.0)
        device.write(1.0, 0.0)
        device.read(0.001)
        device.close()
    assert {r[2] for r in service.forces} == {"04BA"}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gravity_compensation": False}, "gravity compensation is off"),
        ({"calibrated": False}, "not calibrated"),
        ({"device_ids": ()}, "lists no Inverse3"),
    ],
)
def test_the_services_own_settings_are_checked_at_opening(kwargs, message):
    with HaplyService(**kwargs) as service:
        with pytest.raises(DeviceError, match=message):
            open_device(service)
        assert service.messages == 0  # refused before any command


@pytest.mark.parametrize("spec", ["haply:", "haply:a:b", "haply@", "haplyx", "haply:ID@"])
def test_a_malformed_device_name_is_refused(spec):
    from motorlab.devices.haply import parse_spec
    from motorlab.devices.registry import kind_of

    with pytest.raises(DeviceError):
        if kind_of(spec) == "haply":
            parse_spec(spec)


def test_device_names_parse():
    from motorlab.devices.haply import parse_spec
    from motorlab.devices.registry import capabilities_of, kind_of

    assert parse_spec("haply") == (None, None)
    assert parse_spec("haply:049D") == ("049D", None)
    assert parse_spec("haply:049D@ws://h:1") == ("049D", "ws://h:1")
    assert parse_spec("haply@ws://127.0.0.1:10001") == (None, "ws://127.0.0.1:10001")
    assert kind_of("haply@ws://127.0.0.1:10001") == "haply"
    assert capabilities_of("haply").realtime and capabilities_of("haply").has_motors


@pytest.mark.parametrize(
    "inventory",
    ["not json", "[1, 2]", '{"inverse3": 5}', '{"inverse3": [{"device_id": "049D", "config": 3}]}'],
)
def test_a_hostile_inventory_is_one_device_error(inventory):
    import threading

    from websockets.sync.server import serve

    def handler(ws):
        ws.send(inventory)
        for _ in ws:
            ws.send('{"inverse3": []}')

    with serve(handler, "127.0.0.1", 0) as server:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        url = f"ws://127.0.0.1:{server.socket.getsockname()[1]}"
        from motorlab.devices.haply import HaplyDevice

        with pytest.raises(DeviceError):
            HaplyDevice(config(), rate_hz=1000, url=url)
        server.shutdown()


def test_a_reply_that_never_comes_bounds_the_read():
    # The very first force gets no reply.  Before, the silence began 0.2 s into the commands,
    # and on a loaded machine an earlier reply, merely later than 20 ms, raised the same error
    # before the fault had fired (fault_index None); then the unclosed connection held the
    # service's exit for its whole 60 s bound.  Now no reply but the silent one can be waited
    # for within the 20 ms, and the service is waited for until it has taken that command.
    with HaplyService(fault="never", fault_after_s=0.0) as service:
        device = open_device(service, reply_wait_s=0.02)
        try:
            device.start_trial(INFO)  # its reply is waited for 0.5 s, however loaded the machine
            device.read(0.0)  # start_trial's reply
            device.write(0.2, 0.0)  # the first force: never answered
            with pytest.raises(DeviceError, match=r"within 20\.0 ms"):
                device.read(0.001)
            # the service's thread may lag the client's
            wait_for(lambda: service.fault_index is not None, "the service took the force", 30.0)
            assert service.fault_index == 2  # the handshake, start_trial's zero, then this force
            assert device.late_replies == 1
        finally:
            device.close()  # the replies still owed never come: closing gives up, bounded


def test_a_reply_later_than_the_default_wait_ends_the_read(monkeypatch):
    import time

    monkeypatch.delenv("MOTORLAB_HAPLY_REPLY_WAIT_S", raising=False)
    # one reply 5 ms late, 0.05 s into the commands: later than 3 periods at 1000 Hz however
    # quiet the machine (a loaded one may be later still, sooner: the same error)
    with HaplyService(fault="late", fault_after_s=0.05, late_s=0.005) as service:
        device = open_device(service)
        assert device.reply_wait_s == pytest.approx(3 / 1000)
        device.start_trial(INFO)
        with pytest.raises(DeviceError, match=r"within 3\.0 ms"):
            for i in range(5000):  # until the late reply (0.05 s of commands)
                device.read(i / 1000)
                device.write(0.2, 0.0)
                time.sleep(0.001)
        assert device.late_replies == 1
        device.close()


def test_between_trials_a_reply_is_waited_for_at_least_as_long_as_in_a_trial():
    # Before: between trials the wait was a fixed 0.5 s, whatever the reply wait: a reply
    # 1.5 s late, which a 5 s reply wait allows, counted late and the next trial reconnected
    # (on a loaded machine a session's next trial was dropped before its first tick).
    with HaplyService(fault="late", fault_after_s=0.0, late_s=1.5) as service:
        device = open_device(service, reply_wait_s=5.0)
        device.start_trial(INFO)
        device.read(0.0)
        device.write(0.2, 0.0)  # the first force: its reply is the late one
        device.end_trial()
        device.start_trial(INFO)
        device.read(0.0)
        device.close()
    assert service.fault_index == 2  # the handshake, start_trial's zero, then this force
    assert device.late_replies == 0
    assert service.connections == 1  # no reconnection


def test_after_a_restart_the_same_device_is_reconnected_or_none():
    import time

    with HaplyService(fault="restart", fault_after_s=0.05) as service:
        device = open_device(service, reply_wait_s=WATCHDOG_S)  # the only one: 049D
        device.start_trial(INFO)
        with pytest.raises(DeviceError, match="closed the connection"):
            for i in range(5000):
                device.read(i / 1000)
                device.write(0.2, 0.0)
                time.sleep(0.001)
        device.end_trial()
        service.device_ids = ["04BA"]  # the service came back with another device alone
        with pytest.raises(DeviceError, match=r"no Inverse3 '049D'.*04BA"):
            device.start_trial(INFO)
        assert not [r for r in service.forces if r[2] == "04BA"]  # never drove the other one
        device.close()


def test_a_service_that_never_finishes_the_handshake_is_bounded():
    import threading

    from motorlab.devices.haply import HaplyDevice, probe_service

    listener = socket.create_server(("127.0.0.1", 0))
    held = []
    threading.Thread(target=lambda: held.append(listener.accept()), daemon=True).start()
    url = f"ws://127.0.0.1:{listener.getsockname()[1]}"
    try:
        ok, why = probe_service(url, timeout_s=0.3)  # accepts TCP, never answers HTTP
        assert not ok and "does not answer" in why
        with pytest.raises(DeviceError, match="does not answer"):
            HaplyDevice(config(), rate_hz=1000, url=url)
    finally:
        listener.close()


def test_a_bad_reply_wait_is_refused(monkeypatch):
    monkeypatch.setenv("MOTORLAB_HAPLY_REPLY_WAIT_S", "soon")
    with HaplyService() as service:
        with pytest.raises(DeviceError, match="MOTORLAB_HAPLY_REPLY_WAIT_S"):
            open_device(service)
        with pytest.raises(DeviceError, match="positive"):
            open_device(service, reply_wait_s=float("nan"))


def test_opening_waits_for_a_slow_services_inventory_as_long_as_the_environment_says(
    monkeypatch,
):
    # Before: the 2 s bound on the inventory and the 0.5 s one on the handshake's reply were
    # fixed, and a stand-in service on a loaded machine missed them (the sessions of this
    # module failed with "sent no inventory" and "no state reply ... within 500.0 ms").
    monkeypatch.delenv("MOTORLAB_HAPLY_CONNECT_TIMEOUT_S", raising=False)
    with HaplyService(opening_delay_s=2.5) as service:
        # the default bound still holds (on the inventory; or on the connection itself, which
        # a loaded machine can make the first to pass 2 s)
        with pytest.raises(DeviceError, match=r"sent no inventory within 2 s|does not answer"):
            open_device(service)
    monkeypatch.setenv("MOTORLAB_HAPLY_CONNECT_TIMEOUT_S", "20")
    with HaplyService(opening_delay_s=2.5) as service:
        device = open_device(service, reply_wait_s=WATCHDOG_S)
        assert device.id == "049D" and device.connect_timeout_s == 20.0
        device.close()
    assert service.connections == 1


@pytest.mark.parametrize("value", ["soon", "nan", "-1", "0", "inf", "1e999"])
def test_a_bad_connect_timeout_is_refused_before_connecting(value, monkeypatch):
    from motorlab.devices.haply import probe_service

    monkeypatch.setenv("MOTORLAB_HAPLY_CONNECT_TIMEOUT_S", value)
    with HaplyService() as service:
        with pytest.raises(DeviceError, match=r"MOTORLAB_HAPLY_CONNECT_TIMEOUT_S"):
            open_device(service)
        ok, why = probe_service(service.url)  # `motorlab devices` says so in its line
        assert not ok and "MOTORLAB_HAPLY_CONNECT_TIMEOUT_S" in why
        assert service.connections == 0


def test_the_shipped_configuration_loads_for_haply_only():
    assert config().kind == "haply"
    from motorlab.errors import DeviceConfigError

    with pytest.raises(DeviceConfigError, match="expected 'openhaptics'"):
        load_device_config(SHIPPED, kind="openhaptics")
    assert json.loads(json.dumps(config().model_dump(mode="json")))["kind"] == "haply"


# -- motorlab device check ------------------------------------------------------------------


def test_device_check_passes_every_step_through_the_service(tmp_path):
    import subprocess
    import sys

    from .test_device_check import STEP_NAMES, verdicts

    report = tmp_path / "check.json"
    # the check's own watchdog is 1 s: a stall of this machine shorter than that is no failure
    env = {**os.environ, "HOME": str(tmp_path), "MOTORLAB_HAPLY_REPLY_WAIT_S": "1.0",
           **CONNECT_ENV}  # fmt: skip
    # the hand traces the workspace while the check only watches, holds still under a pulse
    with HaplyService(amplitude_m=(0.03, 0.02, 0.0), hand_when_watched=True) as service:
        done = subprocess.run(
            [sys.executable, "-m", "motorlab.cli.main", "device", "check", "--device",
             f"haply@{service.url}", "--config", str(SHIPPED), "--report", str(report)],
            input="y\ny\nq\n", capture_output=True, text=True, env=env, cwd=tmp_path,
            timeout=600, preexec_fn=raised_priority,
        )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert verdicts(done.stdout) == dict.fromkeys(STEP_NAMES, "PASS"), done.stdout
    result = json.loads(report.read_text())
    assert result["passed"] is True and result["config"]["kind"] == "haply"
    x = result["steps"][0]["figures"]
    # the stand-in hand's 50 N/m spring: F / k along the pulse's axis
    assert x["displacement_m"] == pytest.approx(0.3 / 50.0, rel=0.3)
    forces = np.linalg.norm(np.array(service.force_rows()), axis=1)
    assert forces.max() <= 0.3 + 1e-12  # never above the pulse force
    assert forces[-1] == 0.0
    assert service.messages == service.replies
