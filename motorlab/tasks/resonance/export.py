"""What the exports need to know about resonance trials (:data:`VIEW`)."""

from __future__ import annotations

from motorlab.export.common import trial_info
from motorlab.export.view import ExportView

#: A resonance trial's ``ses-`` label is its metadata's ``seating``.
VIEW = ExportView(task="resonance", session_key="seating", read_info=trial_info)
