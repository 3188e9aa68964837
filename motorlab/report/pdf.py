"""Render a :class:`~motorlab.report.document.Report` to PDF with reportlab's platypus.

Same blocks as the HTML, plus page numbers, a table of contents (two passes via
``multiBuild``) and a PDF outline (bookmarks) for every heading.  Text uses the DejaVu Sans
fonts that matplotlib ships, so symbols such as "→", "π" and "²" print on any machine.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from xml.sax.saxutils import escape

from motorlab import __version__
from motorlab.report.document import Figure, Heading, Muted, PageBreak, Paragraph, Report, Table

FONT = "MotorlabSans"
FONT_BOLD = "MotorlabSans-Bold"
FONT_ITALIC = "MotorlabSans-Oblique"
ACCENT = "#1f4e79"


def _register_fonts() -> tuple[str, str, str]:
    from reportlab.lib.fonts import addMapping
    from reportlab.pdfbase import pdfmetrics
    from reportlab.pdfbase.ttfonts import TTFont

    if FONT in pdfmetrics.getRegisteredFontNames():
        return FONT, FONT_BOLD, FONT_ITALIC
    try:
        import matplotlib

        folder = os.path.join(matplotlib.get_data_path(), "fonts", "ttf")
        pdfmetrics.registerFont(TTFont(FONT, os.path.join(folder, "DejaVuSans.ttf")))
        pdfmetrics.registerFont(TTFont(FONT_BOLD, os.path.join(folder, "DejaVuSans-Bold.ttf")))
        pdfmetrics.registerFont(TTFont(FONT_ITALIC, os.path.join(folder, "DejaVuSans-Oblique.ttf")))
    except (OSError, ImportError):  # pragma: no cover - matplotlib always ships DejaVu
        return "Helvetica", "Helvetica-Bold", "Helvetica-Oblique"
    addMapping(FONT, 0, 0, FONT)
    addMapping(FONT, 1, 0, FONT_BOLD)
    addMapping(FONT, 0, 1, FONT_ITALIC)
    addMapping(FONT, 1, 1, FONT_BOLD)
    return FONT, FONT_BOLD, FONT_ITALIC


def _styles():
    from reportlab.lib import colors
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet

    regular, bold, italic = _register_fonts()
    base = getSampleStyleSheet()
    accent = colors.HexColor(ACCENT)
    return {
        "title": ParagraphStyle(
            "title",
            parent=base["Title"],
            fontName=bold,
            fontSize=22,
            leading=27,
            textColor=accent,
            alignment=0,
            spaceAfter=6,
        ),
        "subtitle": ParagraphStyle(
            "subtitle",
            parent=base["Normal"],
            fontName=regular,
            fontSize=11,
            leading=14,
            textColor=colors.HexColor("#5a6470"),
        ),
        "h1": ParagraphStyle(
            "h1",
            parent=base["Heading1"],
            fontName=bold,
            fontSize=15,
            leading=19,
            textColor=accent,
            spaceBefore=10,
            spaceAfter=6,
        ),
        "h2": ParagraphStyle(
            "h2",
            parent=base["Heading2"],
            fontName=bold,
            fontSize=11.5,
            leading=14,
            spaceBefore=8,
            spaceAfter=4,
        ),
        "body": ParagraphStyle(
            "body", parent=base["Normal"], fontName=regular, fontSize=9, leading=12, spaceAfter=5
        ),
        "note": ParagraphStyle(
            "note",
            parent=base["Normal"],
            fontName=italic,
            fontSize=8.5,
            leading=11,
            textColor=colors.HexColor("#5a6470"),
            spaceAfter=5,
        ),
        "warning": ParagraphStyle(
            "warning",
            parent=base["Normal"],
            fontName=bold,
            fontSize=10,
            leading=13,
            textColor=colors.HexColor("#b3261e"),
            borderColor=colors.HexColor("#b3261e"),
            borderWidth=1,
            borderPadding=4,
            backColor=colors.HexColor("#fdecea"),
            spaceBefore=4,
            spaceAfter=8,
        ),
        "caption": ParagraphStyle(
            "caption",
            parent=base["Normal"],
            fontName=regular,
            fontSize=7.5,
            leading=9.5,
            textColor=colors.HexColor("#5a6470"),
            spaceBefore=2,
            spaceAfter=8,
        ),
        "cell": ParagraphStyle("cell", fontName=regular, fontSize=7.5, leading=9),
        "cell_small": ParagraphStyle("cell_small", fontName=regular, fontSize=6.3, leading=7.6),
        "head": ParagraphStyle("head", fontName=bold, fontSize=7.5, leading=9),
        "head_small": ParagraphStyle("head_small", fontName=bold, fontSize=6.3, leading=7.6),
        "toc1": ParagraphStyle(
            "toc1", fontName=bold, fontSize=10, leading=13, leftIndent=0, spaceBefore=3
        ),
        "toc2": ParagraphStyle("toc2", fontName=regular, fontSize=8.5, leading=11, leftIndent=14),
    }


def _cell_text(value) -> str:
    """A table cell's Paragraph markup: escaped, grey for a :class:`Muted` cell."""
    text = escape(str(value))
    return f'<font color="#8a8f96">{text}</font>' if isinstance(value, Muted) else text


def _auto_widths(block: Table, cell, head, width: float, numeric) -> list[float]:
    """Column widths: numbers never wrap, text and headers wrap only when the page is full."""
    from reportlab.pdfbase.pdfmetrics import stringWidth

    pad = 7.0
    natural, minimum = [], []
    for i, name in enumerate(block.columns):
        cells = [str(r[i]) for r in block.rows] or [""]
        longest = max(stringWidth(c, cell.fontName, cell.fontSize) for c in cells)
        head_full = stringWidth(name, head.fontName, head.fontSize)
        head_word = max(stringWidth(w, head.fontName, head.fontSize) for w in name.split() or [""])
        words = max(
            stringWidth(w, cell.fontName, cell.fontSize) for c in cells for w in c.split() or [""]
        )
        natural.append(max(longest, min(head_full, max(longest, head_word) * 1.6), head_word) + pad)
        minimum.append(max(longest if numeric[i] else min(words, 0.35 * width), head_word) + pad)
    if sum(natural) <= width:
        return natural
    if sum(minimum) >= width:
        return [width * m / sum(minimum) for m in minimum]
    share = (width - sum(minimum)) / (sum(natural) - sum(minimum))
    return [m + (n - m) * share for m, n in zip(minimum, natural, strict=True)]


def _table_flowable(block: Table, styles, width: float):
    from reportlab.lib import colors
    from reportlab.lib.styles import ParagraphStyle
    from reportlab.platypus import Paragraph as P
    from reportlab.platypus import Table as T
    from reportlab.platypus import TableStyle

    cell = styles["cell_small" if block.small else "cell"]
    head = styles["head_small" if block.small else "head"]
    numeric = block.numeric or (False,) * len(block.columns)
    right_cell = ParagraphStyle(f"{cell.name}_r", parent=cell, alignment=2)
    right_head = ParagraphStyle(f"{head.name}_r", parent=head, alignment=2)
    header = [P(escape(c), right_head if numeric[i] else head) for i, c in enumerate(block.columns)]
    rows = [
        [P(_cell_text(v), right_cell if numeric[i] else cell) for i, v in enumerate(row)]
        for row in block.rows
    ]
    if block.widths:
        total = sum(block.widths)
        col_widths = [width * w / total for w in block.widths]
    else:
        col_widths = _auto_widths(block, cell, head, width, numeric)
    table = T([header, *rows], colWidths=col_widths, repeatRows=1, hAlign="LEFT")
    table.setStyle(
        TableStyle(
            [
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#f0f3f6")),
                ("LINEABOVE", (0, 0), (-1, 0), 0.6, colors.HexColor("#8a96a3")),
                ("LINEBELOW", (0, 0), (-1, 0), 0.6, colors.HexColor("#8a96a3")),
                ("LINEBELOW", (0, -1), (-1, -1), 0.6, colors.HexColor("#8a96a3")),
                ("ROWBACKGROUNDS", (0, 1), (-1, -1), [colors.white, colors.HexColor("#fafbfc")]),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("LEFTPADDING", (0, 0), (-1, -1), 3),
                ("RIGHTPADDING", (0, 0), (-1, -1), 3),
                ("TOPPADDING", (0, 0), (-1, -1), 1.5),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
            ]
        )
    )
    return table


def _story(report: Report, styles, width: float, height: float) -> list:
    from reportlab.lib.units import cm
    from reportlab.platypus import CondPageBreak, Image, KeepTogether, Spacer
    from reportlab.platypus import PageBreak as PB
    from reportlab.platypus import Paragraph as P
    from reportlab.platypus.tableofcontents import TableOfContents

    story: list = [
        P(escape(report.title), styles["title"]),
        P(escape(report.subtitle), styles["subtitle"]),
        P(
            escape(f"Made by motorlab {__version__} on {report.created_utc} UTC"),
            styles["subtitle"],
        ),
        Spacer(1, 0.6 * cm),
        # the warnings a reader must see first: on the first page, before the contents
        *(P(escape(f"Warning: {line}"), styles["warning"]) for line in report.warnings),
        P("Contents", styles["h1"]),
    ]
    toc = TableOfContents(levelStyles=[styles["toc1"], styles["toc2"]], dotsMinLevel=0)
    story += [toc, PB()]
    pending: list = []  # a heading waits here to be kept with the block that follows it

    def add(flowables: list, *, keep: bool = True) -> None:
        group = [*pending, *flowables]
        pending.clear()
        if keep and len(group) > 1:
            story.append(KeepTogether(group))
        else:
            story.extend(group)

    for block in report.blocks:
        if isinstance(block, Heading):
            style = styles["h1" if block.level == 1 else "h2"]
            para = P(escape(block.text), style)
            para._motorlab_heading = (block.level, block.text, block.anchor)
            if not pending:
                story.append(CondPageBreak(3 * cm))
            pending.append(para)
        elif isinstance(block, Paragraph):
            text = escape(block.text)
            if block.link:
                # An internal link to the heading's bookmark (the same anchor as in the HTML).
                text += (
                    f' <a href="#{escape(block.link, {chr(34): "&quot;"})}" color="#1f4e79">'
                    f"{escape(block.link_text)}</a>"
                )
            add([P(text, styles.get(block.style, styles["body"]))])
        elif isinstance(block, Figure):
            from reportlab.lib.utils import ImageReader

            reader = ImageReader(io.BytesIO(block.png))
            w_px, h_px = reader.getSize()
            w = width * block.width
            h = w * h_px / w_px
            if h > 0.8 * height:
                h = 0.8 * height
                w = h * w_px / h_px
            image = Image(io.BytesIO(block.png), width=w, height=h)
            add([image, P(escape(block.caption), styles["caption"])])
        elif isinstance(block, Table):
            # Captions above tables, so a table that runs onto the next page keeps its title.
            parts = [P(escape(block.caption), styles["caption"])] if block.caption else []
            table = _table_flowable(block, styles, width)
            add([*parts, table], keep=len(block.rows) <= 30)
        elif isinstance(block, PageBreak):
            story.extend(pending)
            pending.clear()
            story.append(PB())
    story.extend(pending)
    return story


def write_pdf(report: Report, path: str | Path) -> Path:
    """Write the report as a PDF (A4) with a contents page, page numbers and bookmarks.

    Returns
    -------
    Path
        ``path``.
    """
    from reportlab.lib import colors
    from reportlab.lib.pagesizes import A4
    from reportlab.lib.units import cm
    from reportlab.platypus import BaseDocTemplate, Frame, PageTemplate

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    styles = _styles()
    regular = styles["body"].fontName
    page_w, page_h = A4
    margin = 1.8 * cm
    frame = Frame(margin, margin, page_w - 2 * margin, page_h - 2 * margin - 0.4 * cm, id="body")

    def on_page(canvas, doc) -> None:
        canvas.saveState()
        canvas.setFont(regular, 7.5)
        canvas.setFillColor(colors.HexColor("#5a6470"))
        canvas.drawString(margin, page_h - margin + 0.2 * cm, f"{report.title} — {report.subtitle}")
        canvas.drawRightString(page_w - margin, margin - 0.9 * cm, f"page {doc.page}")
        canvas.drawString(margin, margin - 0.9 * cm, f"motorlab {__version__}")
        canvas.restoreState()

    class _Doc(BaseDocTemplate):
        def afterFlowable(self, flowable) -> None:
            info = getattr(flowable, "_motorlab_heading", None)
            if info is None:
                return
            level, text, anchor = info
            self.canv.bookmarkPage(anchor)
            self.canv.addOutlineEntry(text, anchor, level=level - 1, closed=level > 1)
            # The contents page draws its entries as Paragraph markup: escape them like every
            # other text, or a heading "<a href=...>" becomes a live link and "x<y" a parse error.
            self.notify("TOCEntry", (level - 1, escape(text), self.page, anchor))

    buf = io.BytesIO()
    doc = _Doc(
        buf,
        pagesize=A4,
        leftMargin=margin,
        rightMargin=margin,
        topMargin=margin,
        bottomMargin=margin,
        title=f"{report.title} — {report.subtitle}",
        author="motorlab",
        subject="Study report",
        creator=f"motorlab {__version__}",
    )
    doc.addPageTemplates([PageTemplate(id="page", frames=[frame], onPage=on_page)])
    from reportlab import rl_config

    # Binary (Flate only) streams: reportlab's ASCII85 armour makes every image and page a
    # quarter larger and is pure Python without its optional C accelerator (a three-participant
    # reaching report: 0.55 -> 0.36 CPU-s, 464 -> 390 KB).  Set for this build only.
    armoured = rl_config.useA85
    rl_config.useA85 = 0
    try:
        doc.multiBuild(_story(report, styles, frame._aW, frame._aH))
    finally:
        rl_config.useA85 = armoured
    path.write_bytes(buf.getvalue())
    return path
