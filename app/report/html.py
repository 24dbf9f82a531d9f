"""The session report as one print-friendly HTML page (figures embedded as PNG data URIs,
no script, an @media print style), the same content as the PDF. Self-contained, so a saved
copy keeps its figures and style; REPORT_CSP is the page's own strict policy."""

from __future__ import annotations

import base64
from html import escape
from typing import Any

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
    phase_rows,
    target_rows,
    target_source,
    visit_rows,
    when,
)

REPORT_CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'"
"""No script at all; only the inline style and the embedded figures."""
STYLE = """
body{font:13px/1.4 system-ui,sans-serif;color:#1b2430;max-width:900px;margin:1.5rem auto;
padding:0 1rem}h1{font-size:1.4rem;margin:.2rem 0}h2{font-size:1.05rem;margin:1.2rem 0 .4rem;
border-bottom:1px solid #dde3ea}table{border-collapse:collapse;width:100%}
td,th{border:1px solid #dde3ea;padding:.25rem .4rem;text-align:left;vertical-align:top;
white-space:pre-line}
th{background:#eef2f6}img{max-width:100%}.muted{color:#6b7785;font-size:.85em}
.note{border-left:3px solid #1f5fa8;padding:.2rem .6rem;margin:.4rem 0;white-space:pre-wrap}
.noprint a{margin-right:1rem}@media print{.noprint{display:none}body{margin:0;max-width:none}
h2{break-after:avoid}table,img{break-inside:avoid}}
"""


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _table(rows: list[list[str]], head: bool = True) -> str:
    out = []
    for i, r in enumerate(rows):
        tag = "th" if head and i == 0 else "td"
        out.append("<tr>" + "".join(f"<{tag}>{escape(c)}</{tag}>" for c in r) + "</tr>")
    return "<table>" + "".join(out) + "</table>"


def render_html(r: dict[str, Any], pdf_href: str = "report.pdf") -> str:
    """The HTML page of a gathered report (app.report.data.gather)."""
    p = r["patient"]
    notes = []
    for n in r["notes"]:
        edit = f" · edited by {escape(str(n['edited_by']))} {when(n['updated_at'])}"
        notes.append(
            f'<div class="note"><div class="muted">{escape(n["author"])} · '
            f"{when(n['created_at'])}{edit if n['edited_by'] else ''}</div>"
            f"{escape(n['text'])}</div>"
        )
    notes_html = "".join(notes) or "<p class=muted>No notes.</p>"
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Session report · {escape(p["name"])}</title><style>{STYLE}</style></head><body>
<p class="noprint"><a href="{escape(pdf_href)}" id="report-pdf">Download PDF</a>
<span class="muted">Print this page with the browser (Ctrl+P): the links are left out.</span></p>
<h1>Session report · {escape(p["name"])}</h1>
<p class="muted">kneetune: PICE impedance tuning of a powered knee prosthesis</p>
{_table([[a, b] for a, b in identity_rows(r)], head=False)}
<h2>Clinical record</h2>{_table(clinical_rows(r), head=False)}
<p class="muted">{escape(not_modelled_text(r))}</p>
<h2>Knee profile: start and end against the normative band and target boxes</h2>
{_img(knee_figure(r), "knee profile at the start and at the end")}
<p class="muted">Normative curve: {escape(r["curve"]["name"])}: {escape(r["curve"]["citation"])}</p>
<h2>Target</h2>{_table(target_rows(r))}<p class="muted">{escape(target_source(r))}</p>
<p>{escape(gvs_text(r))} <span class="muted">{escape(r["gvs"]["citation"])}</span></p>
<h2>Per phase</h2>{_table(phase_rows(r))}<p></p>{_table(param_rows(r))}
<h2 id="knee-left-on">What the knee was left on</h2>
<p>{escape(r["knee_left_on"]["text"])}</p>{_table(left_on_rows(r))}
<h2 id="limits">Limits reached</h2>{_table(limit_rows(r), head=len(limit_rows(r)[0]) > 2)}
<h2>Cost per phase over the session</h2>{_img(cost_figure(r), "stage cost per phase")}
<h2>Emergency stops, overrides, approvals and other actions</h2>{_table(action_rows(r))}
<h2 id="decisions">Values approved, edited, typed or rejected</h2>{_table(decision_rows(r))}
<h2>Clinician's notes</h2>{notes_html}
<h2 id="visits">Visits over time</h2>{_img(gvs_figure(r), "knee GVS per visit")}
{_table(visit_rows(r))}
<p class="muted">Knee GVS: RMS difference (deg) between the mean knee-flexion curve of the
visit's last update and the normative mean at 2 % steps; the band is the GVS of a curve one
normative SD from the mean.</p>
</body></html>"""
