"""Study reports: one content model, rendered to self-contained HTML and to PDF, and figures.

A task's report builder collects blocks and returns a :class:`Report`; the shared room writes it::

    b = Builder()
    b.heading(1, "Summary of findings"); b.para("...")
    provenance_section(b, provenance, created)             # what every report shows
    report = b.report("Study report", subtitle, created)
    write_documents(report, ["report.html", "report.pdf"])

Names load on first use so that ``motorlab --help`` imports neither pandas nor matplotlib.
"""

from __future__ import annotations

from motorlab._util import lazy_exports

_EXPORTS = {
    "ALPHA": "document",
    "Builder": "document",
    "Provenance": "document",
    "Report": "document",
    "fmt": "document",
    "fmt_p": "document",
    "provenance_section": "document",
    "render_html": "html",
    "write_html": "html",
    "write_pdf": "pdf",
    "REPORT_SUFFIXES": "output",
    "ReportWritten": "output",
    "check_outputs": "output",
    "write_documents": "output",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
