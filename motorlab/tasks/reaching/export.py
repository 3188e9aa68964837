"""What the exports need to know about reaching trials (:data:`VIEW`)."""

from __future__ import annotations

from motorlab.export.common import reach_info
from motorlab.export.view import ExportView

#: A reaching trial's ``ses-`` label is its metadata's ``session``.
VIEW = ExportView(task="reaching", session_key="session", read_info=reach_info)
