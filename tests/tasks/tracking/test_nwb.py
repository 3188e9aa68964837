"""The NWB export of a simulated tracking study: judged by nwbinspector (the NWB team's
checker) once the subject columns are recorded with ``motorlab participant``, and read back
with pynwb against the trial files and the manifest."""

from __future__ import annotations

import json

import numpy as np
import pytest
from export.conftest import export_study, nwb_findings
from tasks.tracking.test_live import DOC

from motorlab.recording import StudyLayout, read_trial

pytest.importorskip("pynwb")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A study simulated and exported bare in this process, then ``motorlab participant`` for
    each participant and ``motorlab export --to nwb`` by the commands' ``main()`` here too:
    test_chain.py runs ``simulate`` as a process, tests/cli/test_participant_cli.py
    ``participant`` and tests/export/test_nwb.py ``export --to nwb``."""
    from _cli import motorlab_here

    from motorlab.tasks import get_task

    folder = tmp_path_factory.mktemp("tracking-nwb")
    proto = folder / "short.yaml"
    proto.write_text(DOC.format(plant="{kind: rotation, angle_deg: 30}", rate=250))
    study = folder / "study"
    get_task("tracking").simulate_study(proto, study, participants=2, seed=0)
    assert export_study(study, folder / "bare", to="nwb", jobs=1).complete
    cases = [("participant", study, pid, "--species", "homo sapiens", "--sex", sex, "--age", age)
             for pid, sex, age in (("P01", "F", "27"), ("P02", "M", "91"))]  # fmt: skip
    cases.append(("export", study, "--to", "nwb", "--out", folder / "nwb"))
    for args in cases:
        code, _out, err = motorlab_here(*args)
        assert code == 0, err
    return study, folder


def test_nwbinspector_finds_nothing_serious_once_the_subjects_are_recorded(exported):
    study, folder = exported
    files = sorted((folder / "nwb").rglob("*.nwb"))
    assert len(files) == 2
    for path in files:
        found = nwb_findings(path, validate=True)
        assert found == [], [(m.check_function_name, m.message) for m in found]
    # Before the subjects were recorded the checker named exactly what was missing.
    for path in sorted((folder / "bare").rglob("*.nwb")):
        assert sorted(m.check_function_name for m in nwb_findings(path)) == [
            "check_subject_age", "check_subject_sex", "check_subject_species_exists",
        ]  # fmt: skip


def test_every_tracking_file_reads_back_as_the_study(exported):
    from pynwb import NWBHDF5IO

    study, folder = exported
    layout = StudyLayout(study)
    compared = 0
    for session in layout.find_sessions():
        manifest = json.loads(session.manifest_path.read_text())
        files = sorted(layout.iter_trial_files(session.participant, session.seating),
                       key=lambda f: f.run)  # fmt: skip
        nwb = (folder / "nwb" / f"sub-{session.participant}"
               / f"sub-{session.participant}_ses-{session.seating}_behavior.nwb")  # fmt: skip
        with NWBHDF5IO(str(nwb), "r") as io:
            f = io.read()
            assert f.subject.species == "Homo sapiens"
            assert f.subject.age == ("P27Y" if session.participant == "P01" else "P89Y/")
            trials = f.trials.to_dataframe()
            assert list(trials["run"]) == [e["run"] for e in manifest["trials"]]
            assert list(trials["phase"]) == ["baseline", "exposure"]
            hand = f.acquisition["Position"].spatial_series["hand_position"].data[:]
            target = f.stimulus["target_position"].data[:]
            at = 0
            for tf in files:
                s = read_trial(tf.path).samples
                n = len(s)
                np.testing.assert_array_equal(hand[at : at + n, 0], s["hand_x_m"])
                np.testing.assert_array_equal(hand[at : at + n, 1], s["hand_y_m"])
                np.testing.assert_array_equal(target[at : at + n, 0], s["target_x_m"])
                at += n
                compared += 1
            assert at == hand.shape[0]
    assert compared == 4
