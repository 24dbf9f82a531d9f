"""The report's figures as PNG bytes (matplotlib, Agg backend: no display needed).

knee_figure(): mean knee profile of the first and of the last update over the normative mean
+/- 1 SD band, with each phase's target box (peak angle +/- 1.5 deg, peak time +/- 3 % of the
cycle). cost_figure(): stage cost per phase and update (log scale), triangles at policy
updates. gvs_figure(): the knee Gait Variable Score of each of the patient's visits against
the normative band's GVS.
"""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator

from plant.types import PHASES

PHASE_COLORS = {"STF": "#1f6fb4", "STE": "#e07b00", "SWF": "#2a9d3a", "SWE": "#8b4fc4"}
"""Same colours as the dashboard (static/js/dom.js)."""
DPI = 150


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def knee_figure(report: dict[str, Any], width_in: float = 7.0, height_in: float = 3.2) -> bytes:
    c = report["curve"]
    fig, ax = plt.subplots(figsize=(width_in, height_in))
    lo = [m - s for m, s in zip(c["mean_deg"], c["sd_deg"], strict=True)]
    hi = [m + s for m, s in zip(c["mean_deg"], c["sd_deg"], strict=True)]
    ax.fill_between(
        c["pct"], lo, hi, color="#8c9aa8", alpha=0.25, lw=0, label="normative mean ± 1 SD"
    )
    ax.plot(c["pct"], c["mean_deg"], color="#6b7785", ls="--", lw=1)
    for t in c["targets"]:
        (x0, x1), (y0, y1) = t["pct_range"], t["deg_range"]
        col = PHASE_COLORS[t["phase"]]
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc=col + "40", ec=col, lw=1.2))
        ax.annotate(t["phase"], (x1 + 0.8, y1), fontsize=7, color=col, va="top")
    pct = [100.0 * i / 100 for i in range(101)]
    if report.get("profile_start"):
        ax.plot(
            pct,
            report["profile_start"],
            color="#c4161c",
            lw=1.6,
            ls=":",
            label="start (first update)",
        )
    if report.get("profile_end"):
        ax.plot(pct, report["profile_end"], color="#111827", lw=2.0, label="end (last update)")
    ax.set_xlim(0, 100)
    ax.set_xlabel("gait cycle (%)")
    ax.set_ylabel("knee flexion (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return _png(fig)


def cost_figure(report: dict[str, Any], width_in: float = 7.0, height_in: float = 2.6) -> bytes:
    fig, ax = plt.subplots(figsize=(width_in, height_in))
    any_data = False
    for p in PHASES:
        pts = [(k, g) for k, g in report["costs"][p] if isinstance(g, (int, float))]
        if not pts:
            continue
        any_data = True
        ks = [k for k, _ in pts]
        gs = [max(float(g), 1e-5) for _, g in pts]
        ax.plot(ks, gs, color=PHASE_COLORS[p], lw=1.4, label=p)
        marks = set(report["policy_marks"][p])
        mk = [(k, g) for k, g in zip(ks, gs, strict=True) if k in marks]
        if mk:
            mx, my = zip(*mk, strict=True)
            ax.scatter(mx, my, marker="v", color=PHASE_COLORS[p], s=18, zorder=3)
    if any_data:
        ax.set_yscale("log")
        ax.legend(fontsize=7, ncol=4, loc="best", framealpha=0.85)
    else:
        ax.text(0.5, 0.5, "no impedance update yet", ha="center", transform=ax.transAxes)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("impedance update")
    ax.set_ylabel("stage cost (▼ policy update)")
    ax.grid(alpha=0.3)
    return _png(fig)


def gvs_figure(report: dict[str, Any], width_in: float = 7.0, height_in: float = 2.2) -> bytes:
    visits = report["visits"]
    fig, ax = plt.subplots(figsize=(width_in, height_in))
    n = list(range(1, len(visits) + 1))
    gvs = [v["gvs_deg"] if v["gvs_deg"] is not None else float("nan") for v in visits]
    band = [v["band_gvs_deg"] if v["band_gvs_deg"] is not None else float("nan") for v in visits]
    ax.plot(n, band, color="#6b7785", ls="--", lw=1.2, marker="_", ms=18,
            label="normative band (GVS of 1 SD)")  # fmt: skip
    ax.plot(n, gvs, color="#1f6fb4", lw=1.8, marker="o", label="knee GVS")
    here = [i for i, v in enumerate(visits, 1) if report["session"]["id"] in v["sessions"]]
    for i in here:
        ax.axvline(i, color="#111827", lw=0.8, alpha=0.4)
    top = max([x for x in gvs + band if x == x] or [5.0])  # NaN != NaN: visits not walked
    ax.set_xlim(0.5, len(visits) + 0.5)
    ax.set_ylim(0, 1.3 * top + 0.5)
    ax.set_xticks(n)
    ax.set_xlabel("visit (grey line: this session's)")
    ax.set_ylabel("knee GVS (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _png(fig)
