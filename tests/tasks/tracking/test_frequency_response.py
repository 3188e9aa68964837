"""motorlab.analysis.frequency_response against independent computations, and its refusals.

References: scipy.signal's ``freqz`` of a filter run over a periodic signal in steady state, and
python-control's ``frequency_response`` of the simulated tracker's closed loop built from its
parts (a trapezoid integrator, a delay of whole ticks, the plant), noise-free, to 1e-6.
"""

from __future__ import annotations

import numpy as np
import pytest

from motorlab.analysis import frequency_response
from motorlab.errors import AnalysisError
from motorlab.tasks import loads_protocol

RATE = 100.0


def _periodic(freqs, n, rng):
    t = np.arange(n) / RATE
    return sum(np.sin(2 * np.pi * f * t + rng.uniform(-np.pi, np.pi)) for f in freqs)


def test_equals_scipy_freqz_of_a_filter_in_steady_state():
    from scipy import signal

    rng = np.random.default_rng(1)
    freqs = np.array([0.3, 0.7, 1.3, 2.9, 7.1])  # whole periods in 10 s
    n = 1000
    x = _periodic(freqs, n, rng)
    b, a = signal.butter(3, 4.0, fs=RATE)
    # three periods of the input: the filter's transient is gone by the last one
    y = signal.lfilter(b, a, np.tile(x, 3))[-n:]
    _, want = signal.freqz(b, a, worN=freqs, fs=RATE)
    got = frequency_response(x, y, rate_hz=RATE, frequencies_hz=freqs)
    assert np.allclose(got, want, rtol=0, atol=1e-8)


def _tracking_doc(plant: str) -> str:
    # a lead-in of 40 s: the loop's transient is below 1e-9 when the analysed periods start
    return f"""\
format_version: 1
task: tracking
name: lti
trial_s: 60.0
target:
  period_s: 20.0
  lead_in_s: 40.0
  x_frequencies_hz: [0.25, 0.55, 0.85, 1.15, 1.55, 2.05]
  y_frequencies_hz: [0.35, 0.65, 0.95, 1.45, 1.85, 2.15]
  peak_speed_m_s: 0.2
phases:
  - {{name: one, trials: 1, plant: {plant}}}
rates: {{haptic_hz: 500, display_hz: 60}}
"""


def _control_closed_loop(tracker, plant_matrix: np.ndarray, psi_deg: float, f_hz):
    """python-control: h = (I + G P)^-1 G t, G = C R(-psi), C the discrete tracker."""
    import control

    dt = 1 / tracker.rate_hz
    ki = tracker.crossover_rad_s * dt / 2
    delay = control.tf([1.0], [1.0] + [0.0] * tracker.delay_ticks, dt)
    c = control.tf([ki, ki], [1.0, -1.0], dt) * delay
    a = np.radians(-psi_deg)
    r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    cs = control.ss(c)  # SISO: converted without Slycot; the loop is built in state space
    g = control.series(control.append(cs, cs), control.ss([], [], [], r, dt))
    p = control.ss([], [], [], plant_matrix, dt)
    loop = control.feedback(g, p)
    resp = control.frequency_response(loop, 2 * np.pi * np.asarray(f_hz))
    return np.moveaxis(np.asarray(resp.complex), -1, 0)  # (n, 2, 2)


@pytest.mark.parametrize(
    "plant, psi, matrix",
    [("{kind: direct}", 0.0, np.eye(2)),
     ("{kind: rotation, angle_deg: 45}", 20.0,
      np.array([[np.cos(np.pi / 4), -np.sin(np.pi / 4)], [np.sin(np.pi / 4), np.cos(np.pi / 4)]]))],
    ids=["direct", "rotation-45"],
)  # fmt: skip
def test_a_noise_free_trial_recovers_python_control_response_to_1e6(plant, psi, matrix):
    from motorlab.tasks.tracking.signals import components, lead_in_ticks, target_path, trial_phases
    from motorlab.tasks.tracking.tracker import TrackerParams, participant_tracker, track

    protocol = loads_protocol(_tracking_doc(plant), filename="lti.yaml")
    rng = np.random.default_rng(5)
    comps = components(protocol, *trial_phases(protocol, rng))
    tx, ty = target_path(protocol, comps)
    params = TrackerParams(motor_noise_m=0.0, crossover_spread=0.0, delay_spread=0.0)
    tracker = participant_tracker(params, 500.0, rng)
    out = track(tracker, protocol, protocol.phases[0].plant, psi, tx, ty, rng)
    n0 = lead_in_ticks(protocol)
    for axis, col, freqs, ref in (("x", 0, comps.x_hz, tx), ("y", 1, comps.y_hz, ty)):
        want = _control_closed_loop(tracker, matrix, psi, freqs)[:, :, col]
        for out_axis, row in (("x", 0), ("y", 1)):
            got = frequency_response(ref[n0:], out[f"hand_{out_axis}"][n0:], rate_hz=500.0,
                                     frequencies_hz=freqs)  # fmt: skip
            assert np.max(np.abs(got - want[:, row])) < 1e-6, (axis, out_axis)


BAD = [
    (dict(reference=np.ones((4, 4))), "reference: expected a 1-D array"),
    (dict(response=np.ones(99)), "response: expected the reference's length (100"),
    (dict(reference=np.r_[np.nan, np.ones(99)]), "reference: expected finite values"),
    (dict(frequencies_hz=[0.35]), "completes 0.35 periods"),
    (dict(frequencies_hz=[50.0]), "below the Nyquist"),
    (dict(frequencies_hz=[0.0]), "above 0"),
    (dict(frequencies_hz=[2.0]), "no power at 2 Hz"),
    (dict(rate_hz=float("nan")), "rate_hz"),
    (dict(rate_hz=True), "rate_hz"),
    (dict(frequencies_hz=[]), "frequencies_hz"),
    (dict(reference=["a"] * 100), "reference: expected a 1-D array of numbers"),
]  # fmt: skip


@pytest.mark.parametrize("over, needle", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_input_is_refused_with_a_motorlab_error(over, needle):
    t = np.arange(100) / RATE
    args = {"reference": np.sin(2 * np.pi * 1.0 * t), "response": np.cos(2 * np.pi * t),
            "rate_hz": RATE, "frequencies_hz": [1.0], **over}  # fmt: skip
    with pytest.raises(AnalysisError) as info:
        frequency_response(args.pop("reference"), args.pop("response"), **args)
    assert needle in str(info.value)


def test_the_package_name_is_the_function():
    # motorlab.analysis.frequency_response is the function itself (its module has another name)
    import motorlab.analysis as analysis
    from motorlab.analysis.periodic_response import frequency_response as direct

    assert analysis.frequency_response is direct
