"""The session report as a PDF, written with fpdf2 (pure Python, no browser needed).

fpdf2 was chosen over reportlab: it is a small pure-Python package (its only dependencies,
Pillow, fontTools and defusedxml, are tiny or already installed), actively maintained, embeds
the matplotlib PNGs and TrueType subsets directly, and has a table API that is enough for a
two-page report. The text uses DejaVu Sans shipped inside matplotlib (Unicode: θ, ±, ·), so
no system font is needed.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import matplotlib
from fpdf import FPDF
from fpdf.fonts import FontFace

from app.report.figures import cost_figure, gvs_figure, knee_figure
from app.report.fmt import (
    action_rows,
    clinical_rows,
    decision_rows,
    gvs_text,
    identity_rows,
    left_on_rows,
    limit_rows,
    not_modelled_text,
    param_rows,
    params_text,
    phase_rows,
    target_rows,
    target_source,
    visit_rows,
    when,
)

FONT_DIR = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
FONT = "DejaVu"


class _Report(FPDF):
    title_line = ""

    def footer(self) -> None:
        self.set_y(-12)
        self.set_font(FONT, size=7)
        self.set_text_color(110)
        self.cell(0, 5, f"{self.title_line} · page {self.page_no()}/{{nb}}", align="C")


def _heading(pdf: FPDF, text: str) -> None:
    pdf.ln(2)
    pdf.set_font(FONT, "B", 11)
    pdf.set_text_color(20)
    pdf.cell(0, 7, text, new_x="LMARGIN", new_y="NEXT")
    pdf.set_font(FONT, size=8)


def _table(pdf: FPDF, rows: list[list[str]], widths: tuple[float, ...], head: bool = True) -> None:
    pdf.set_font(FONT, size=7.5)
    style = FontFace(emphasis="BOLD", fill_color=(232, 236, 241))
    with pdf.table(
        col_widths=widths,
        headings_style=style if head else None,
        first_row_as_headings=head,
        line_height=4.2,
        text_align="LEFT",
        padding=0.8,
    ) as table:
        for r in rows:
            row = table.row()
            for c in r:
                row.cell(c)
    pdf.ln(1)


def _small(pdf: FPDF, text: str) -> None:
    if text:
        pdf.set_font(FONT, size=6.5)
        pdf.multi_cell(0, 3.2, text, align="L", new_x="LMARGIN", new_y="NEXT")
        pdf.set_font(FONT, size=8)


def render_pdf(r: dict[str, Any]) -> bytes:
    """The PDF bytes of a gathered report (app.report.data.gather)."""
    pdf = _Report(orientation="P", unit="mm", format="A4")
    pdf.add_font(FONT, "", str(FONT_DIR / "DejaVuSans.ttf"))
    pdf.add_font(FONT, "B", str(FONT_DIR / "DejaVuSans-Bold.ttf"))
    p, s = r["patient"], r["session"]
    pdf.title_line = f"kneetune session report · {p['name']} · {when(s['created_at'])}"
    pdf.set_title(f"kneetune session report: {p['name']}")
    pdf.set_author("kneetune")
    pdf.set_margins(14, 12, 14)
    pdf.set_auto_page_break(True, margin=16)
    pdf.add_page()
    pdf.set_font(FONT, "B", 15)
    pdf.cell(0, 9, f"Session report · {p['name']}", new_x="LMARGIN", new_y="NEXT")
    pdf.set_font(FONT, size=8)
    pdf.set_text_color(90)
    pdf.cell(
        0,
        5,
        "kneetune: PICE impedance tuning of a powered knee prosthesis",
        new_x="LMARGIN",
        new_y="NEXT",
    )
    pdf.set_text_color(20)
    _table(pdf, [[a, b] for a, b in identity_rows(r)], (30, 152), head=False)
    _heading(pdf, "Clinical record")
    _table(pdf, clinical_rows(r), (50, 132), head=False)
    _small(pdf, not_modelled_text(r))

    _heading(pdf, "Knee profile: start and end against the normative band and target boxes")
    pdf.image(io.BytesIO(knee_figure(r)), w=170)
    pdf.set_font(FONT, size=6.5)
    _small(pdf, f"Normative curve: {r['curve']['name']} — {r['curve']['citation']}")

    pdf.set_font(FONT, size=8)
    pdf.multi_cell(0, 4, gvs_text(r), new_x="LMARGIN", new_y="NEXT")
    _small(pdf, r["gvs"]["citation"])

    _heading(pdf, "Target")
    _table(pdf, target_rows(r), (30, 40, 50, 62))
    pdf.set_font(FONT, size=7)
    pdf.multi_cell(0, 3.6, target_source(r))

    _heading(pdf, "Per phase")
    _table(pdf, phase_rows(r), (30, 34, 34, 44, 22, 18))
    _table(pdf, param_rows(r), (36, 48, 48, 50))

    _heading(pdf, "What the knee was left on")
    pdf.multi_cell(0, 4, r["knee_left_on"]["text"], new_x="LMARGIN", new_y="NEXT")
    _table(pdf, left_on_rows(r), (36, 48, 48, 50))
    _heading(pdf, "Limits reached")
    limits = limit_rows(r)
    if len(limits[0]) == 2:
        _table(pdf, limits, (30, 152), head=False)
    else:
        _table(pdf, limits, (14, 30, 50, 36, 18, 34))

    if pdf.will_page_break(72):  # keep the heading with its figure
        pdf.add_page()
    _heading(pdf, "Cost per phase over the session")
    pdf.image(io.BytesIO(cost_figure(r)), w=170)

    _heading(pdf, "Emergency stops, overrides, approvals and other actions")
    _table(pdf, action_rows(r), (38, 26, 118))

    _heading(pdf, "Values approved, edited, typed or rejected")
    _table(pdf, decision_rows(r), (30, 22, 32, 98))

    _heading(pdf, "Clinician's notes")
    if not r["notes"]:
        pdf.cell(0, 5, "No notes.", new_x="LMARGIN", new_y="NEXT")
    for n in r["notes"]:
        pdf.set_font(FONT, "B", 8)
        edited = f", edited by {n['edited_by']} {when(n['updated_at'])}" if n["edited_by"] else ""
        pdf.cell(
            0, 5, f"{n['author']} · {when(n['created_at'])}{edited}", new_x="LMARGIN", new_y="NEXT"
        )
        pdf.set_font(FONT, size=8)
        pdf.multi_cell(0, 4, n["text"])
        pdf.ln(1)
    if pdf.will_page_break(60):  # keep the heading with its figure
        pdf.add_page()
    _heading(pdf, "Visits over time")
    pdf.image(io.BytesIO(gvs_figure(r)), w=170)
    _table(pdf, visit_rows(r), (36, 44, 16, 16, 40, 30))
    _small(
        pdf,
        "Knee GVS: RMS difference (deg) between the mean knee-flexion curve of the visit's last "
        "update and the normative mean at 2 % steps; the band is the GVS of a curve one "
        "normative SD from the mean.",
    )
    pdf.ln(2)
    pdf.set_font(FONT, size=6.5)
    pdf.set_text_color(110)
    pdf.multi_cell(
        0,
        3.2,
        "Left on the knee per phase: "
        + "; ".join(f"{ph['phase']}: {params_text(ph['final'])}" for ph in r["phases"]),
    )
    return bytes(pdf.output())
