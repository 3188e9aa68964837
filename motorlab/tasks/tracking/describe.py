"""``motorlab protocol schedule`` and ``motorlab protocol bode`` for tracking protocols.

The schedule is one participant's deterministic plan: T (the analysed period), the lead-in,
the whole periods analysed per trial, the excited frequencies of each axis (multiple of 1/T,
amplitude, period), the phases with their trials and plant, and each trial's target phases as
drawn from the protocol's seed, the participant and the user's seed (what a live or simulated
session runs).  A ``system`` plant's line adds its frequency response X2/X1 at every excited
frequency (python-control).  The Bode figure is the resonance task's (|X2/X1| and |F/X1| of
each ``system`` plant, :func:`motorlab.report.figures.bode_figure`), with the response at the
excited frequencies marked; a protocol whose plants are all static (gain 1, or a 2x2 matrix)
has no virtual system to plot and is refused in one line, as a reaching protocol is.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from motorlab.errors import UsageError


def _excited(protocol) -> list[dict]:
    from motorlab.tasks.tracking.protocol import target_amplitudes

    t = protocol.target
    x_amp, y_amp = target_amplitudes(protocol)
    return [{"axis": axis, "hz": f, "multiple": round(f * t.period_s), "amplitude_m": a,
             "period_s": 1.0 / f}
            for axis, freqs, amps in (("x", t.x_frequencies_hz, x_amp),
                                      ("y", t.y_frequencies_hz, y_amp))
            for f, a in zip(freqs, amps, strict=True)]  # fmt: skip


def _plant_words(plant) -> str:
    """One line of what a plant does to the hand."""
    from motorlab.tasks.tracking.signals import plant_matrix

    if plant.kind == "direct":
        return "direct: static, gain 1"
    if plant.kind == "system":
        return f"system: m {plant.m:g} kg, b {plant.b:g} N s/m, k {plant.k:g} N/m, G {plant.G:g}"
    (a, b), (c, d) = plant_matrix(plant)
    what = (f"rotation {plant.angle_deg:g} deg" if plant.kind == "rotation"
            else f"mirror about {plant.axis_deg:g} deg")  # fmt: skip
    return f"{what}: static, matrix [[{a:.3f}, {b:.3f}], [{c:.3f}, {d:.3f}]]"


def _response(plant, freqs: np.ndarray) -> list[dict] | None:
    """X2/X1 of a ``system`` plant at ``freqs`` (python-control), None for a static one."""
    from motorlab.tasks.tracking.signals import plant_system

    system = plant_system(plant)
    if system is None:
        return None
    h = _response_values(system, freqs)
    return [{"hz": float(f), "gain": float(abs(v)), "phase_deg": math.degrees(np.angle(v))}
            for f, v in zip(freqs, h, strict=True)]  # fmt: skip


def schedule_info(protocol, participant: str, *, seed: int) -> dict:
    """One participant's plan of a tracking protocol, as ``protocol schedule --json`` prints it."""
    from motorlab.devices.simbase import stream_rng
    from motorlab.protocol.schedule import check_participant_id
    from motorlab.tasks.tracking.signals import trial_phases
    from motorlab.tasks.tracking.simulate import plan_session

    check_participant_id(participant)  # the id a session's folder would be named by
    plan = plan_session(protocol, participant, seed=seed)
    t = protocol.target
    excited = _excited(protocol)
    freqs = np.array([e["hz"] for e in excited])
    phases, run = [], 1
    for phase in protocol.phases:
        phases.append({"name": phase.name, "trials": phase.trials, "first_run": run,
                       "plant": phase.plant.model_dump(),
                       "plant_words": _plant_words(phase.plant),
                       "response": _response(phase.plant, freqs)})  # fmt: skip
        run += phase.trials
    trials = []
    for run, trial in enumerate(plan.trials, 1):
        x_rad, y_rad = trial_phases(protocol, stream_rng(protocol.seed, participant, seed,
                                                         "trial", run))  # fmt: skip
        trials.append({"run": run, "phase": trial.phase, "index_in_phase": trial.index_in_phase,
                       "plant": trial.plant["kind"], "x_phases_rad": x_rad.tolist(),
                       "y_phases_rad": y_rad.tolist()})  # fmt: skip
    return {
        "protocol": protocol.name,
        "participant": participant,
        "seed": seed,
        "rate_hz": protocol.rates.haptic_hz,
        "trial_s": protocol.trial_s,
        "period_s": t.period_s,
        "base_hz": 1.0 / t.period_s,
        "lead_in_s": t.lead_in_s,
        "periods": protocol.periods,
        "frequencies": excited,
        "phases": phases,
        "trials": trials,
    }


def schedule_lines(protocol, participant: str, *, seed: int, as_json: bool) -> str:
    """What ``motorlab protocol schedule`` prints for a tracking protocol."""
    info = schedule_info(protocol, participant, seed=seed)
    if as_json:
        return json.dumps(info, indent=2)
    lines = [
        f"participant {participant}: {len(info['trials'])} trials of {info['trial_s']:g} s at "
        f"{info['rate_hz']:g} Hz",
        f"T {info['period_s']:g} s (base {info['base_hz']:g} Hz), lead-in "
        f"{info['lead_in_s']:g} s, {info['periods']} period(s) analysed a trial",
    ]
    for axis in ("x", "y"):
        on = [e for e in info["frequencies"] if e["axis"] == axis]
        if on:
            lines.append(f"{axis} excited: " + ", ".join(
                f"{e['hz']:g} Hz ({e['multiple']}/T, {e['amplitude_m'] * 1e3:.1f} mm, "
                f"period {e['period_s']:.3g} s)" for e in on))  # fmt: skip
    for p in info["phases"]:
        last = p["first_run"] + p["trials"] - 1
        lines.append(f"{p['name']:<14} {p['trials']:>4} trials (runs {p['first_run']}-{last}), "
                     f"{p['plant_words']}")  # fmt: skip
        if p["response"] is not None:
            lines.append(" " * 15 + "X2/X1: " + ", ".join(
                f"{r['hz']:g} Hz {r['gain']:.3f} {r['phase_deg']:+.1f} deg"
                for r in p["response"]))  # fmt: skip
    return "\n".join(lines)


def save_plant_bode(protocol, out: Path) -> Path:
    """Write the Bode figure of the protocol's ``system`` plants to ``out`` (.png, .svg,
    .pdf): |X2/X1| and |F/X1| over the excited band, the excited frequencies marked.

    Raises
    ------
    UsageError
        ``out`` of another kind; a protocol whose plants are all static.
    """
    from motorlab.report.figures import FIG_FORMATS, bode_figure, plain_text, pyplot
    from motorlab.tasks.tracking.signals import plant_system

    out = Path(out)
    if out.suffix.lower() not in FIG_FORMATS:
        raise UsageError(
            f"{out}: expected a .png, .svg or .pdf file name, found '{out.suffix or 'no suffix'}'"
        )
    from motorlab.engine import VirtualSystem

    # the curves are labelled by phase; python-control's systems keep the engine's plain label
    # (it refuses a name with a dot, which a plant's words have)
    plants = [p for p in protocol.phases if plant_system(p.plant) is not None]
    systems = [VirtualSystem(p.plant.m, p.plant.b, p.plant.k, p.plant.G,
                             label=f"{p.name}: {_plant_words(p.plant)}") for p in plants]  # fmt: skip
    if not systems:
        kinds = sorted({_plant_words(p.plant) for p in protocol.phases})
        raise UsageError(f"protocol bode: tracking protocol '{protocol.name}' has static plants "
                         f"only ({'; '.join(kinds)}): no virtual system to plot")  # fmt: skip
    excited = _excited(protocol)
    freqs = np.array([e["hz"] for e in excited])
    band = np.logspace(math.log10(freqs.min() / 2), math.log10(freqs.max() * 2), 600)
    fig = bode_figure(systems, f_hz=band)
    ax_pos = fig.axes[0]
    curves = ax_pos.get_lines()[: len(plants)]  # then the first system's natural frequency
    for line, phase in zip(curves, plants, strict=True):
        for axis, marker in (("x", "o"), ("y", "s")):
            f = np.array([e["hz"] for e in excited if e["axis"] == axis])
            if f.size:  # python-control's X2/X1 at the excited frequencies
                gain = np.abs(_response_values(plant_system(phase.plant), f))
                ax_pos.semilogx(f, 20 * np.log10(gain), marker, color=line.get_color(), ms=6,
                                mfc="none", label=f"excited on {axis}")  # fmt: skip
    ax_pos.legend(fontsize=7, loc="lower left")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for ax in fig.axes:  # a band under a decade: plain numbers, no crowded minor labels
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks([f for f in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20) if band[0] <= f <= band[-1]])
    fig.suptitle(plain_text(f"{protocol.name}: tracking plants (cursor = x2 of the engine)"))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    pyplot().close(fig)
    return out


def _response_values(system, freqs: np.ndarray) -> np.ndarray:
    from motorlab.tasks.tracking.signals import control_response

    return control_response(system.position_tf(), freqs)
