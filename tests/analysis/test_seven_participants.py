"""Seven participants give the source's df (4, 24) in every seating (docs/task.md §4).

The shipped protocol with its learning sessions shortened (2 trials of 5 s, a criterion over
those 2, no extension), 2 s wash-outs, one catch block and 12 s catch trials switching at 5 s
(one of the catch timings of ``tests/_protocols.py``), so the whole 7 x 6 study simulates and
analyses in seconds (10 learning trials and 10 s wash-outs cost 26 s of CPU, 10 s learning
trials and 20 s catch trials 16 s, these 10 s with the simulation in this process); the
systems, the seatings and the design of the statistics are the shipped protocol's.  Its
validity section keeps force-saturated trials: at this seed six catch trials ask for more than
the 10 N the guard allows, and the default rule would leave those cells empty and the seating
to the mixed model, which is not what this test is about.
"""

from __future__ import annotations

from pathlib import Path

from motorlab.analysis import AnalysisOptions, analyze_study
from motorlab.session.simulate import simulate_study

ROOT = Path(__file__).resolve().parents[2]


def test_seven_participants_give_df_4_24_in_every_seating(tmp_path):
    text = (ROOT / "protocols" / "erdogan2014-resonance.yaml").read_text()
    for old, new in (("trials_first_day: 40", "trials_first_day: 2"),
                     ("trials_later_days: 20", "trials_later_days: 2"),
                     ("{window: 10, required: 8,", "{window: 2, required: 2,"),  # criterion
                     ("max_extensions: 3", "max_extensions: 0"),
                     ("system: low_nominal, duration_s: 10,",
                      "system: low_nominal, duration_s: 2,"),
                     ("    trial_duration_s: 10\n", "    trial_duration_s: 5\n"),  # learning
                     ("trial_duration_s: 20\n    switch_time_s: 10",
                      "trial_duration_s: 12\n    switch_time_s: 5")):  # fmt: skip
        assert old in text
        text = text.replace(old, new)
    text += "validity: {exclude: [no_movement, catch_not_applied]}\n"
    protocol = tmp_path / "short-learning.yaml"
    protocol.write_text(text)
    study = tmp_path / "study"
    simulate_study(protocol, study, participants=7, blocks=1, seed=11, jobs=1)
    results = analyze_study(study, options=AnalysisOptions(bootstrap=0), jobs=2)
    trials = results.trials
    saturated = trials[trials["status"] == "force_saturated"]
    assert len(saturated) and not saturated["excluded"].any()  # counted, kept by the rule
    anova = results.anova
    assert sorted(anova["seating"].unique()) == ["S1", "S2", "S3", "S4", "S5", "S6"]
    assert set(anova["method"]) == {"rm_anova"}
    assert (anova["df1"] == 4).all() and (anova["df2"] == 24).all()
    assert (anova["n_participants"] == 7).all()
    # every seating x metric x estimator has its ten Bonferroni pairs
    pairs = results.pairwise.groupby(["seating", "metric", "estimator"]).size()
    assert (pairs == 10).all()
