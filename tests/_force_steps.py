"""The force-step rule, checked on recorded trial files: no tick changes the commanded force by
more than the safety guard's bound (``max_force_rate_n_per_s`` over the haptic rate), but the
catch switch.

:func:`check_trial` judges one file; :func:`recorded_trials` finds the trial files sessions
recorded under a folder (files in a session folder with its ``session.json``: the project's
recorders write one next to every trial; trial files a test builds by hand, and damaged ones,
are not a session's).  ``tests/conftest.py`` runs the check over every session the test suite
records.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from motorlab.errors import MotorlabError
from motorlab.protocol.models import DEFAULT_MAX_FORCE_RATE_N_PER_S
from motorlab.recording import read_manifest, read_trial

#: Floating-point slack on the bound (the guard scales a step a few ulps below it).
SLACK = 1e-9


@dataclass(frozen=True)
class StepCheck:
    """What :func:`check_trial` found in one trial file."""

    path: Path
    max_step_n: float  # largest per-tick change of the commanded force (declared step aside), N
    bound_n: float  # the guard's per-tick bound for the file's protocol and rate, N
    tick: int  # where the largest step is (-1: before tick 0; n: after the last tick)
    guarded: bool  # the file records the guard's envelope (its first and last steps count)

    @property
    def ok(self) -> bool:
        return self.max_step_n <= self.bound_n * (1 + SLACK) + SLACK

    def describe(self) -> str:
        return (
            f"{self.path}: the commanded force steps {self.max_step_n:.4g} N at tick "
            f"{self.tick}, above the bound of {self.bound_n:.4g} N per tick"
        )


def _rate_bound_n_per_s(record) -> float:
    """The protocol's ``max_force_rate_n_per_s`` (the largest it declares), else the default."""
    raw = record.attachments.get("protocol.yaml")
    return _declared_bound(bytes(raw)) if raw else DEFAULT_MAX_FORCE_RATE_N_PER_S


@functools.lru_cache(maxsize=256)
def _declared_bound(raw: bytes) -> float:
    """The bound a protocol file declares (cached: a session's trials all attach the same
    protocol, and parsing it was most of the check's time)."""
    found: list[float] = []

    def walk(node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "max_force_rate_n_per_s" and isinstance(value, int | float):
                    found.append(float(value))
                else:
                    walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    try:
        walk(yaml.safe_load(raw))
    except yaml.YAMLError:
        pass
    return max(found) if found else DEFAULT_MAX_FORCE_RATE_N_PER_S


def check_trial(path: Path) -> StepCheck:
    """The largest per-tick step of the commanded force in the trial file at ``path``.

    The force vector is (``force_cmd_n``, ``force_y_n``) for resonance (and any task whose
    samples have ``force_cmd_n``) and (``force_x_n``, ``force_y_n``) for reaching.  A trial that went through the guard (its envelope is
    recorded) starts from zero force and ends at zero, so the step onto its first tick and off
    its last count too, unless the device refused the ramp's writes (``device_error``: nothing
    can drive it then).  The step at a ``switch`` event's tick is the paradigm's own and is
    left out.  Trials without an envelope (format 1 files; simulated reaching, whose learner
    no guard acts on) are judged on their inner steps.
    """
    record = read_trial(path)
    s = record.samples
    # the x axis's commanded force: force_cmd_n (resonance, and tasks along one axis) or
    # force_x_n (planar tasks); the other is force_y_n in both
    x_name = "force_cmd_n" if "force_cmd_n" in s.dtype.names else "force_x_n"
    force = np.column_stack([s[x_name], s["force_y_n"]])
    rate = record.metadata.get("rate_hz")
    if not isinstance(rate, int | float) or not rate > 0:
        rate = 1.0 / float(s["t_s"][1] - s["t_s"][0]) if len(s) > 1 else 1000.0
    bound = _rate_bound_n_per_s(record) / float(rate)
    guarded = bool(len(s)) and bool(np.isfinite(s["envelope"]).all())
    types = {e["type"] for e in record.events}
    if guarded:
        tail = [] if "device_error" in types else [np.zeros(2)]
        force = np.vstack([np.zeros(2), force, *tail])
        first = -1
    else:
        first = 0
    if len(force) < 2:
        return StepCheck(path, 0.0, bound, 0, guarded)
    steps = np.hypot(*np.diff(force, axis=0).T)
    # steps[k] is the change onto tick first + k + 1
    for event in record.events:
        if event["type"] == "switch":
            k = round(float(event["t_s"]) * float(rate)) - first - 1
            if 0 <= k < steps.size:
                steps[k] = 0.0
    k = int(np.argmax(steps))
    return StepCheck(path, float(steps[k]), bound, first + k + 1, guarded)


def recorded_trials(root: Path) -> list[Path]:
    """Trial files under ``root`` that a session recorded (listed in their folder's manifest)."""
    out = []
    for manifest in sorted(root.rglob("session.json")):
        if not manifest.is_file():  # a FIFO or a folder of the hostile tests: never opened
            continue
        try:
            listed = read_manifest(manifest).get("trials", [])
        except (MotorlabError, OSError, RecursionError):
            continue  # a damaged manifest (the hostile tests write those on purpose)
        if not isinstance(listed, list):
            continue
        names = {t.get("file") for t in listed if isinstance(t, dict)}
        out += [manifest.parent / n for n in sorted(n for n in names if isinstance(n, str))]
    return [p for p in out if p.is_file()]


def _digest(path: Path) -> bytes:
    """A digest of the file's bytes."""
    digest = hashlib.blake2b(digest_size=16)
    with path.open("rb") as fh:
        while chunk := fh.read(1 << 20):
            digest.update(chunk)
    return digest.digest()


def _stat_key(st) -> tuple[int, ...]:
    """Which file, and which version of it: a file rewritten, touched or replaced gets
    another key (its size, modification or change time, or inode differs)."""
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


#: What a damaged or foreign file makes the check raise (the hostile tests write those on
#: purpose): such a file is not counted.
_UNREADABLE = (MotorlabError, OSError, ValueError, KeyError, IndexError, RecursionError)


class Judge:
    """One worker's judgement of the trial files its tests record, each file once.

    :meth:`judge` decodes a file unless this file, unchanged since (same inode, size and
    times), was judged before, or its bytes equal those of a file judged before (the same
    trial copied into another test's folder by ``shutil.copytree`` of a shared study).  Bytes
    are compared only between files of equal size, so a file no other judged file matches in
    size is decoded without being hashed.  The suite's conftest judges each test's
    ``tmp_path`` when the test ends (its files still in the page cache), every other folder
    under the worker's temporary root at the end of a module, and the whole root again at the
    end of the session, where only what changed or was missed is decoded.
    """

    def __init__(self) -> None:
        self.checked = 0  # files decoded and judged
        self.bad: list[StepCheck] = []
        self._seen: set[tuple[int, ...]] = set()  # stat keys of the files judged or matched
        # size -> [(path, stat key when judged)] of the files decoded; digests by path
        self._by_size: dict[int, list[tuple[Path, tuple[int, ...]]]] = {}
        self._digests: dict[Path, bytes] = {}
        self._folders: set[Path] = set()

    def _judged_digest(self, path: Path, key: tuple[int, ...]) -> bytes | None:
        """The digest of the bytes judged at ``path``; None if the file changed since."""
        if path not in self._digests:
            try:
                if _stat_key(path.stat()) != key:
                    return None
                self._digests[path] = _digest(path)
            except OSError:
                return None
        return self._digests[path]

    def _is_a_copy(self, path: Path, size: int) -> bool:
        """Whether the bytes at ``path`` equal those of a file already judged."""
        same_size = self._by_size.get(size)
        if not same_size:
            return False
        digest = _digest(path)
        return any(self._judged_digest(p, k) == digest for p, k in same_size)

    def judge(self, paths) -> list[StepCheck]:
        """Judge ``paths`` (those not judged before); the files that break the rule."""
        bad = []
        for path in paths:
            try:
                key = _stat_key(path.stat())
                if key in self._seen:
                    continue
                self._seen.add(key)
                if self._is_a_copy(path, key[2]):
                    continue
                result = check_trial(path)
            except _UNREADABLE:
                continue
            self.checked += 1
            self._by_size.setdefault(key[2], []).append((path, key))
            if not result.ok:  # NaN included
                bad.append(result)
        self.bad += bad
        return bad

    def judge_folder(self, folder: Path) -> list[StepCheck]:
        """Judge the trials sessions recorded under ``folder``, and note it as judged."""
        self._folders.add(folder)
        return self.judge(recorded_trials(folder))

    def judge_new_folders(self, root: Path) -> list[StepCheck]:
        """Judge every folder directly under ``root`` not judged yet (links aside: they name a
        folder that is judged itself)."""
        bad = []
        try:
            entries = sorted(root.iterdir())
        except OSError:
            return bad
        for entry in entries:
            if entry not in self._folders and not entry.is_symlink() and entry.is_dir():
                bad += self.judge_folder(entry)
        return bad


def check_all(paths) -> tuple[int, list[StepCheck]]:
    """(files checked, the files that break the rule); unreadable files are not counted, and a
    file whose bytes equal one already checked counts once."""
    judge = Judge()
    judge.judge(paths)
    return judge.checked, judge.bad
