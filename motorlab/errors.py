"""The exceptions motorlab raises for problems a person can act on.

Every expected failure derives from :class:`MotorlabError` and from the built-in exception that
fits it, so callers can catch either.  The CLI prints these in one or two lines and exits with
code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class MotorlabError(Exception):
    """Root of every error motorlab raises on purpose."""


class ProtocolError(MotorlabError, ValueError):
    """A protocol file is malformed, non-physical or inconsistent."""


class EngineError(MotorlabError, ValueError):
    """A virtual system or simulation request is invalid (e.g. a non-physical system)."""


class EquivalenceError(EngineError):
    """Systems declared equivalent do not share the transfer function they should."""


class RecordingError(MotorlabError, OSError):
    """A trial file or study folder cannot be written or read as asked."""


class CorruptFileError(RecordingError):
    """A trial file is truncated or damaged.  ``salvageable`` tells whether part can be read."""

    def __init__(self, message: str, *, salvageable: bool = False) -> None:
        super().__init__(message)
        self.salvageable = salvageable


class MissingFileError(RecordingError, FileNotFoundError):
    """A file that should be there (a trial file, a manifest) is not."""


class DataExistsError(RecordingError, FileExistsError):
    """Writing would overwrite a participant's existing data."""


class SessionError(MotorlabError, RuntimeError):
    """A session cannot start, continue or resume as asked."""


class DeviceError(MotorlabError, RuntimeError):
    """A device cannot be opened, or its link failed."""


class DeviceConfigError(MotorlabError, ValueError):
    """A device configuration file is malformed or asks for what the device cannot do."""


class AnalysisError(MotorlabError, ValueError):
    """Input to the analysis is not a study, or not one this analysis can use."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """Return ``"; did you mean 'x'?"`` for the closest of ``choices``, or ``""`` if none is close."""
    options = [str(c) for c in choices]
    folded = [c for c in options if c.lower() == str(word).lower()]
    match = folded or difflib.get_close_matches(str(word), options, n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""


class UsageError(MotorlabError, ValueError):
    """A command was asked for something it cannot do (bad option value, wrong file type)."""


class ExportError(MotorlabError, ValueError):
    """A study cannot be exported as asked (bad format, an output folder in the way)."""
