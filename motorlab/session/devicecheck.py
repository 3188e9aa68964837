"""A first-session hardware check with the operator (``motorlab device check``).

Before the first participant sits at a new device (or after its configuration changed), the
operator and :func:`run_device_check` go through four steps, each with a pass/fail verdict:

1. ``pulse +x``: a gentle force pulse along the task's +x (well under the device's limit).  The
   handle must move along +x as the device reports it through the configuration's axis mapping,
   and the operator must confirm it moved the expected way.  A flipped ``force_sign`` or axis
   sign moves it the other way: the step fails and names the fields to check.
2. ``pulse +y``: the same along the task's +y.
3. ``workspace``: force off, the operator traces the workspace by hand; each task axis must
   reach ``min_travel_m`` on both sides of the configured centre (a wrong ``centre_m`` or an
   axis that does not move fails here).
4. ``abort``: a gentle force is held until the operator presses the abort key; the force must
   ramp to zero through the safety guard's ramp.

After a failed force step the remaining steps are not run (a wrong configuration must not
render more force).  The pulse force is the lowest of the settings' ``pulse_force_n``, the
check's own ceiling :data:`motorlab.limits.MAX_CHECK_FORCE_N` and ``pulse_fraction`` of the
device's continuous limit, whatever the configuration says.  Every end of a force step goes
through the safety guard's ramp to zero: its normal end, a trip (a non-finite or out-of-range
hand), Ctrl-C or SIGTERM, and an error of the device (whatever the SDK raised, an error text
that is not UTF-8 included); the error is raised once the force is zero.

The check runs in the calling process at ``rate_hz``: loop-paced devices are paced here
(sleeping to each deadline), callback-paced ones by their servo thread.  It knows nothing of
terminals or files: the operator is an object with ``say``, ``confirm`` and ``abort_pressed``
(:class:`Operator`), and :func:`write_check_report` writes the result.

The operator's interface and the terminal operator are in :mod:`.devicecheck_operator`, the
report's path check and writer in :mod:`.devicecheck_report`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from motorlab import limits
from motorlab.devices.base import PACING_CALLBACK, TrialInfo
from motorlab.errors import DeviceError, UsageError
from motorlab.session.devicecheck_operator import Operator, TerminalOperator
from motorlab.session.devicecheck_report import (
    REPORT_FORMAT,
    check_report_path,
    write_check_report,
)
from motorlab.session.rtloop import lock_memory, raise_priority, wait_until
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.session.signals import StopSignals

STEPS = ("pulse +x", "pulse +y", "workspace", "abort")
#: The longest the operator is given for a step, s.
MAX_STEP_TIMEOUT_S = 600.0
#: The longest a pulse's phases (settle, rise, hold) may last, s.
MAX_PHASE_S = 5.0


@dataclass(frozen=True)
class CheckSettings:
    """How gentle, long and strict the check is.

    Attributes
    ----------
    rate_hz : float
        Loop rate of the check, Hz (OpenHaptics' servo scheduler is set to it), from
        :data:`motorlab.limits.MIN_CHECK_RATE_HZ` to :data:`motorlab.limits.MAX_HAPTIC_HZ`.
    pulse_force_n : float
        Peak force of the pulses and of the abort step's hold, N; at most
        :data:`motorlab.limits.MAX_CHECK_FORCE_N`, and lowered to ``pulse_fraction`` of the
        device's continuous limit where that is lower.
    pulse_fraction : float
        The largest share of the device's continuous-force limit a pulse may use.
    settle_s, ramp_s, hold_s : float
        A pulse: zero force for ``settle_s`` (the baseline position), a raised-cosine rise over
        ``ramp_s``, ``hold_s`` at the peak (the displaced position: its last half), the same fall.
    min_displacement_m : float
        The smallest displacement along the pulse's axis that counts as a movement, m.
    trace_timeout_s : float
        How long the operator has to trace the workspace, s.
    min_travel_m : float
        How far each task axis must be traced on both sides of the centre, m.
    abort_timeout_s : float
        How long the abort step waits for the abort key, s.
    workspace_limit_m, ramp_down_s : float
        The safety guard's workspace limit during force steps (m) and its ramp (s).
    realtime_priority : bool
        Ask, before the device opens, for the scheduling a session's loop process gets
        (SCHED_FIFO where the system allows it, else nice -10; best effort), and lock the
        process's memory once the device is open.  For good: the calling process keeps it.
        ``motorlab device check`` sets it, so the check sees the rates a session would; off by
        default for callers that share their process.
    """

    rate_hz: float = 1000.0
    pulse_force_n: float = 0.3
    pulse_fraction: float = 0.25
    settle_s: float = 0.3
    ramp_s: float = 0.15
    hold_s: float = 0.4
    min_displacement_m: float = 0.002
    trace_timeout_s: float = 30.0
    min_travel_m: float = 0.015
    abort_timeout_s: float = 30.0
    workspace_limit_m: float = 0.15
    ramp_down_s: float = 0.05
    realtime_priority: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.realtime_priority, bool):
            raise UsageError(
                f"realtime_priority: expected true or false, found {self.realtime_priority!r}"
            )
        # Checked here, before anything opens or moves: a value that fails after the check has
        # run (an infinite rate in the report, a rate of 1e-9 Hz that never ends) is refused.
        bounds = {
            "rate_hz": (limits.MIN_CHECK_RATE_HZ, limits.MAX_HAPTIC_HZ),
            "pulse_force_n": (0.0, limits.MAX_CHECK_FORCE_N),
            "pulse_fraction": (0.0, 1.0),
            "settle_s": (0.0, MAX_PHASE_S),
            "ramp_s": (0.0, MAX_PHASE_S),
            "hold_s": (0.0, MAX_PHASE_S),
            "min_displacement_m": (0.0, 0.1),
            "trace_timeout_s": (0.0, MAX_STEP_TIMEOUT_S),
            "min_travel_m": (0.0, 0.5),
            "abort_timeout_s": (0.0, MAX_STEP_TIMEOUT_S),
            "workspace_limit_m": (0.0, 1.0),
            "ramp_down_s": (0.0, 0.1),
        }
        for name, (low, high) in bounds.items():
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and low <= value <= high and value > 0):
                unit = name.rsplit("_", 1)[-1] if "_" in name else ""
                unit = {"hz": " Hz", "n": " N", "s": " s", "m": " m"}.get(unit, "")
                low_text = f"from {low:g}" if low > 0 else "above 0"
                raise UsageError(
                    f"{name}: expected a number {low_text} up to {high:g}{unit}, found {value!r}"
                )


@dataclass(frozen=True)
class StepResult:
    """One step: its name, the verdict, one line saying why, and what was measured."""

    name: str
    passed: bool | None  # None: not run
    detail: str
    figures: dict = field(default_factory=dict)

    @property
    def line(self) -> str:
        verdict = {True: "PASS", False: "FAIL", None: "SKIP"}[self.passed]
        return f"{verdict}  {self.name:<9} {self.detail}"


@dataclass(frozen=True)
class CheckResult:
    """The whole check: which device, the effective pulse force, every step."""

    device: str
    pulse_force_n: float
    steps: tuple[StepResult, ...]

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.steps)


def pulse_force_n(settings: CheckSettings, device_limit_n: float) -> float:
    """The pulse's peak force, N: the settings' value, at most the check's own ceiling
    (:data:`motorlab.limits.MAX_CHECK_FORCE_N`) and ``pulse_fraction`` of the device's limit."""
    limit = float(device_limit_n)
    if not (limit > 0):  # NaN included
        raise DeviceError(f"device: expected a positive continuous-force limit, found {limit!r}")
    return min(float(settings.pulse_force_n), limits.MAX_CHECK_FORCE_N,
               settings.pulse_fraction * limit)  # fmt: skip


def run_device_check(
    device, *, operator: Operator, settings: CheckSettings = CheckSettings(), name: str = ""
) -> CheckResult:
    """Run the four steps of the module docstring on an opened ``device``.

    Parameters
    ----------
    device : Device
        An opened device with motors (its ``capabilities`` say how it is paced and its limit).
    operator : Operator
        Answers the questions and presses the abort key.
    settings : CheckSettings
        Forces, durations and thresholds.
    name : str
        The device as named on the command line (for the result).

    Returns
    -------
    CheckResult
        One :class:`StepResult` per step of :data:`STEPS`, ``passed=None`` for steps not run.

    Raises
    ------
    DeviceError
        The device failed (the force was zeroed and disabled first).
    """
    caps = device.capabilities
    force_n = pulse_force_n(settings, caps.max_continuous_force_n)
    driver = _Driver(device, settings.rate_hz, callback=caps.pacing == PACING_CALLBACK)
    steps: list[StepResult] = []
    for axis in ("x", "y"):
        step = _pulse_step(driver, operator, settings, axis, force_n)
        steps.append(step)
        operator.say(step.line)
        if not step.passed:
            break
    else:
        for run in (_trace_step, _abort_step):
            step = run(driver, operator, settings, force_n)
            steps.append(step)
            operator.say(step.line)
            if not step.passed and run is _trace_step:
                break
    done = {s.name for s in steps}
    for skipped in STEPS:
        if skipped not in done:
            steps.append(StepResult(skipped, None, "not run: an earlier step failed"))
            operator.say(steps[-1].line)
    return CheckResult(device=name or device.name, pulse_force_n=force_n, steps=tuple(steps))


def device_check(
    spec: str,
    config_path: Path,
    *,
    operator: Operator,
    report_path: Path,
    settings: CheckSettings = CheckSettings(),
    overwrite: bool = False,
) -> CheckResult:
    """Open ``spec`` with the configuration at ``config_path``, run the check, write the report.

    Raises
    ------
    DeviceError
        ``spec`` is not a device with a configuration file, its binding or library is missing
        (one line naming the extra or the variable), or the device failed.
    DeviceConfigError
        The configuration file is invalid (one line, ``FILE:LINE: field: ...``).
    DataExistsError
        ``report_path`` exists and ``overwrite`` is False (checked before anything moves).
    UsageError
        ``report_path`` cannot be written (checked before anything moves, see
        :func:`check_report_path`).
    SessionError
        The report could not be written after the check (disk full, ...); nothing is left
        under its name.
    """
    from motorlab.devices.config import load_device_config
    from motorlab.devices.registry import CONFIGURED, kind_of, open_device, require_binding

    check_report_path(report_path, overwrite=overwrite)
    kind = kind_of(spec)
    if kind not in CONFIGURED:
        raise DeviceError(
            f"device check: expected a device with a configuration file ({', '.join(CONFIGURED)}), "
            f"found {spec!r}"
        )
    config = load_device_config(config_path, kind=kind)
    require_binding(kind)
    scheduling = raise_priority() if settings.realtime_priority else "normal"
    device = open_device(spec, participant="device-check", device_config=config,
                         rate_hz=settings.rate_hz)  # fmt: skip
    if settings.realtime_priority:
        # After the device is open, so that its library's pages are locked as well.
        scheduling = f"{scheduling}, {lock_memory()}"
    try:
        result = run_device_check(device, operator=operator, settings=settings, name=spec)
    finally:
        device.close()
    from motorlab.session.recorder import utc_now

    context = {
        "created_utc": utc_now(),
        "config": {
            "file": str(config_path),
            "sha256": config.sha256,  # of the bytes validated, not of a second read
            **config.model_dump(mode="json"),
        },
        "rate_hz": settings.rate_hz,
        "scheduling": scheduling,
    }
    write_check_report(result, report_path, context=context, overwrite=overwrite)
    return result


# -- driving the device ------------------------------------------------------------------------


class _Driver:
    """Runs ``tick(i, t_s, hand) -> (fx, fy) or None`` at ``rate_hz`` until it returns None.

    Loop-paced devices are paced here; callback-paced ones call it from their servo thread.
    The tick's force goes to the device as returned (the tick applies the step's guard).  A
    step with force on ends through its guard's ramp on every path: Ctrl-C or SIGTERM, or an
    error of the device's read (or of the tick), abort the guard and the following ticks
    command its ramp to exactly zero; then :class:`~motorlab.session.signals.Interrupted` or
    a one-line :class:`~motorlab.errors.DeviceError` is raised.
    """

    def __init__(self, device, rate_hz: float, *, callback: bool) -> None:
        self.device = device
        self.rate_hz = float(rate_hz)
        self.callback = callback

    def run(self, tick: Callable, *, guard: SafetyGuard | None) -> None:
        """Run ``tick``; ``guard`` is the step's guard (None: a step with force output off)."""
        device = self.device
        period = 1.0 / self.rate_hz
        if guard is not None:
            info = TrialInfo(participant="device-check", seating="", run=0, kind="check",
                             duration_s=0.0, rate_hz=self.rate_hz)  # fmt: skip
            device.start_trial(info)
        state: dict = {"i": 0, "stop": None, "error": None}

        def step(_now: float) -> bool:
            i = state["i"]
            t = i * period
            state["i"] = i + 1
            if state["stop"] is None:
                if signals.received is not None:
                    state["stop"] = f"interrupted by {signals.received}"
                else:
                    try:
                        out = tick(i, t, device.read(t))
                    except Exception as exc:  # the device boundary: whatever the SDK raised
                        state["error"] = exc
                        state["stop"] = "device error"
                    else:
                        if out is None:
                            device.write(0.0, 0.0)
                            return False
                        device.write(*(out if guard is not None else (0.0, 0.0)))
                        return True
                if guard is not None:
                    guard.abort(state["stop"], t_s=t)  # starts the ramp unless one runs already
            if guard is None:  # force output is off: nothing to ramp
                device.write(0.0, 0.0)
                return False
            # The guard is tripped: whatever the hand, apply() returns the ramp's next value,
            # which reaches exactly zero after ramp_down_s.
            fx, fy = guard.apply(t, 0.0, 0.0, 0.0, 0.0)
            device.write(fx, fy)
            return guard.ramping

        with StopSignals() as signals:
            try:
                if self.callback:
                    device.serve_ticks(step, self.rate_hz)
                else:
                    deadline = time.perf_counter()
                    while step(deadline):
                        deadline += period
                        wait_until(deadline)
            finally:
                device.end_trial()
            signals.check()
        if state["error"] is not None:
            raise DeviceError(
                f"device check stopped: {error_text(state['error'])} (the force was ramped to zero)"
            )


def error_text(exc: BaseException, *, limit: int = 300) -> str:
    """One printable line describing ``exc``, whatever bytes an SDK put in it.

    A :class:`UnicodeDecodeError` (an SDK error text that is not UTF-8) shows the text it
    failed on, decoded with replacement characters; bytes arguments are decoded the same way.
    """
    if isinstance(exc, UnicodeDecodeError):
        raw = bytes(exc.object).decode("utf-8", errors="replace")
        text = f"an error text that is not UTF-8: {raw!r}"
    elif isinstance(exc, DeviceError):
        text = str(exc)
    else:
        parts = [a.decode("utf-8", errors="replace") if isinstance(a, bytes | bytearray)
                 else str(a) for a in exc.args]  # fmt: skip
        text = f"{type(exc).__name__}: {' '.join(parts)}".rstrip(": ")
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _guard(settings: CheckSettings, force_n: float) -> SafetyGuard:
    limits = SafetySettings(
        force_limit_n=force_n,
        workspace_limit_m=settings.workspace_limit_m,
        ramp_down_s=settings.ramp_down_s,
        watchdog_period_s=1.0,
    )
    return SafetyGuard(limits, settings.rate_hz)


def _pulse_step(driver, operator, settings: CheckSettings, axis: str, force_n: float):
    rate = settings.rate_hz
    n_settle = max(2, round(settings.settle_s * rate))
    n_ramp = max(1, round(settings.ramp_s * rate))
    n_hold = max(2, round(settings.hold_s * rate))
    n_total = n_settle + 2 * n_ramp + n_hold + n_settle
    guard = _guard(settings, force_n)
    along = {"x": [], "y": []}
    shape: list[float] = []
    operator.say(
        f"pulse +{axis}: hold the handle lightly at the centre; a {force_n:.2f} N pulse along "
        f"the task's +{axis} follows."
    )

    stop_at = [n_total]

    def tick(i, t, hand):
        if i >= stop_at[0]:
            return None
        k = i - n_settle
        if k < 0 or k >= 2 * n_ramp + n_hold:
            s = 0.0
        elif k < n_ramp:
            s = 0.5 - 0.5 * math.cos(math.pi * k / n_ramp)
        elif k < n_ramp + n_hold:
            s = 1.0
        else:
            s = 0.5 + 0.5 * math.cos(math.pi * (k - n_ramp - n_hold) / n_ramp)
        along["x"].append(hand.x_m)
        along["y"].append(hand.y_m)
        shape.append(s)
        f = force_n * s
        fx, fy = guard.apply(t, hand.x_m, hand.v_m_s, f if axis == "x" else 0.0,
                             f if axis == "y" else 0.0, y_m=hand.y_m, vy_m_s=hand.vy_m_s)  # fmt: skip
        if guard.tripped and stop_at[0] == n_total:
            stop_at[0] = i + guard.ramp_ticks + 1  # through the ramp to zero, then stop
        return fx, fy

    driver.run(tick, guard=guard)
    if guard.tripped:
        return StepResult(f"pulse +{axis}", False, f"the safety guard tripped: {guard.trip_reason}")
    positions = along[axis]
    base = _mean(positions[n_settle // 2 : n_settle])
    held = _mean(positions[n_settle + n_ramp + n_hold // 2 : n_settle + n_ramp + n_hold])
    other = "y" if axis == "x" else "x"
    cross = _mean(along[other][n_settle + n_ramp + n_hold // 2 : n_settle + n_ramp + n_hold])
    cross -= _mean(along[other][n_settle // 2 : n_settle])
    moved = held - base
    figures = {"force_n": force_n, "displacement_m": moved, f"displacement_{other}_m": cross}
    where = ("the way block 1 moves right on the screen" if axis == "x"
             else "across the shaking axis, to the side the configuration calls +y")  # fmt: skip
    answer = operator.confirm(f"Did the handle move along the task's +{axis} ({where})?")
    figures["operator_confirmed"] = answer
    mm = 1e3 * moved
    if not math.isfinite(moved):
        return StepResult(f"pulse +{axis}", False, "the handle's position was not finite", figures)
    if moved <= -settings.min_displacement_m:
        detail = (f"moved {mm:+.1f} mm, against the force: check force_sign and the sign of "
                  f"axes.{axis} in the configuration")  # fmt: skip
        return StepResult(f"pulse +{axis}", False, detail, figures)
    if moved < settings.min_displacement_m:
        detail = (f"moved {mm:+.1f} mm (less than {1e3 * settings.min_displacement_m:g} mm): "
                  f"is axes.{axis} the device axis the handle moves along?")  # fmt: skip
        return StepResult(f"pulse +{axis}", False, detail, figures)
    if not answer:
        detail = (f"the device reported {mm:+.1f} mm along +{axis}, but the operator saw "
                  f"otherwise: check axes.{axis} in the configuration")  # fmt: skip
        return StepResult(f"pulse +{axis}", False, detail, figures)
    return StepResult(f"pulse +{axis}", True, f"moved {mm:+.1f} mm along +{axis}, confirmed",
                      figures)  # fmt: skip


def _trace_step(driver, operator, settings: CheckSettings, _force_n: float):
    need = settings.min_travel_m
    n_max = max(1, round(settings.trace_timeout_s * settings.rate_hz))
    span = {"x": [math.inf, -math.inf], "y": [math.inf, -math.inf]}
    nonfinite = [0]
    operator.say(
        f"workspace: force is off. Move the handle slowly to both ends of the workspace along x, "
        f"then along y ({1e3 * need:g} mm from the centre at least), then back to the centre."
    )

    def tick(i, t, hand):
        for a, value in (("x", hand.x_m), ("y", hand.y_m)):
            if not math.isfinite(value):
                nonfinite[0] += 1
                continue
            lo, hi = span[a]
            span[a] = [min(lo, value), max(hi, value)]
        reached = all(lo <= -need and hi >= need for lo, hi in span.values())
        return None if reached or i + 1 >= n_max else (0.0, 0.0)

    driver.run(tick, guard=None)
    figures = {f"{a}_{end}_m": (v if math.isfinite(v) else None)
               for a, (lo, hi) in span.items() for end, v in (("min", lo), ("max", hi))}  # fmt: skip
    short = [a for a, (lo, hi) in span.items() if not (lo <= -need and hi >= need)]
    text = ", ".join(f"{a} {_mm(lo)} to {_mm(hi)} mm" for a, (lo, hi) in span.items())
    if nonfinite[0]:
        return StepResult("workspace", False, f"{nonfinite[0]} non-finite positions; {text}",
                          figures)  # fmt: skip
    if short:
        detail = (
            f"{text}: {' and '.join(short)} not traced {1e3 * need:g} mm on both sides "
            f"within {settings.trace_timeout_s:g} s (is centre_m the workspace centre?)"
        )
        return StepResult("workspace", False, detail, figures)
    return StepResult("workspace", True, text, figures)


def _abort_step(driver, operator, settings: CheckSettings, force_n: float):
    rate = settings.rate_hz
    guard = _guard(settings, force_n)
    n_ramp = max(1, round(settings.ramp_s * rate))
    n_max = n_ramp + max(1, round(settings.abort_timeout_s * rate))
    poll_every = max(1, round(0.01 * rate))
    state = {"pressed_tick": None, "end_tick": None, "zero_tick": None}
    operator.say(
        f"abort: a {force_n:.2f} N force along +x is held; press the abort key (q or ESC) now."
    )

    def tick(i, t, hand):
        if state["end_tick"] is not None and i >= state["end_tick"]:
            return None
        if state["end_tick"] is None:
            if i >= n_max:
                guard.abort("no abort key", t_s=t)
                state["end_tick"] = i + guard.ramp_ticks + 1
            elif i >= n_ramp and i % poll_every == 0 and operator.abort_pressed():
                # Only once the force is fully on, so the ramp it starts is measured.
                guard.abort("operator abort", t_s=t)
                state["pressed_tick"] = i
                state["end_tick"] = i + guard.ramp_ticks + 1
        s = 0.5 - 0.5 * math.cos(math.pi * min(i, n_ramp) / n_ramp)
        fx, fy = guard.apply(t, hand.x_m, hand.v_m_s, force_n * s, 0.0, y_m=hand.y_m,
                             vy_m_s=hand.vy_m_s)  # fmt: skip
        if state["pressed_tick"] is not None and state["zero_tick"] is None and fx == fy == 0.0:
            state["zero_tick"] = i
        return fx, fy

    driver.run(tick, guard=guard)
    pressed, zero = state["pressed_tick"], state["zero_tick"]
    if pressed is None:
        why = guard.trip_reason if guard.trip_type == "safety" else "no abort key"
        return StepResult("abort", False,
                          f"{why} within {settings.abort_timeout_s:g} s (force ramped to zero)")  # fmt: skip
    if zero is None:
        return StepResult("abort", False, "the force did not reach zero after the abort key")
    ramp_s = (zero - pressed) / rate
    figures = {"ramp_to_zero_s": ramp_s, "ramp_down_s": settings.ramp_down_s}
    if ramp_s > settings.ramp_down_s + 1.5 / rate:
        return StepResult("abort", False, f"force reached zero {1e3 * ramp_s:.0f} ms after the "
                          f"key, more than the {1e3 * settings.ramp_down_s:g} ms ramp", figures)  # fmt: skip
    return StepResult("abort", True, f"abort key heard; force ramped to zero in "
                      f"{1e3 * ramp_s:.0f} ms", figures)  # fmt: skip


def _mean(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return sum(values) / len(values) if values else math.nan


def _mm(value: float) -> str:
    return f"{1e3 * value:+.0f}" if math.isfinite(value) else "?"


__all__ = [
    "REPORT_FORMAT",
    "STEPS",
    "CheckResult",
    "CheckSettings",
    "Operator",
    "StepResult",
    "TerminalOperator",
    "check_report_path",
    "device_check",
    "run_device_check",
    "write_check_report",
]
