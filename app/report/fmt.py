"""Number, time and parameter formatting shared by the PDF and the HTML report."""

from __future__ import annotations

import datetime as dt
from typing import Any

PARAM_COLUMNS = (
    ("k_nm_per_deg", "K", "Nm/deg", 3),
    ("theta_e_deg", "θe", "deg", 2),
    ("c_nms_per_deg", "C", "Nm s/deg", 4),
)
"""(field, symbol, unit, decimals) of the three parameters of a phase."""


def num(v: Any, digits: int = 2, unit: str = "") -> str:
    if not isinstance(v, (int, float)):
        return "–"
    s = f"{v:.{digits}f}"
    return f"{s} {unit}".strip()


def when(unix_s: float | None) -> str:
    """UTC date and time (the server's clock; the report says so)."""
    if not unix_s:
        return "–"
    return dt.datetime.fromtimestamp(unix_s, tz=dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def duration(s: float | None) -> str:
    if s is None:
        return "–"
    m, sec = divmod(round(s), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {sec:02d} s"


def params_text(p: dict[str, float] | None) -> str:
    """'K 5.000 Nm/deg · θe 7.50 deg · C 0.0600 Nm s/deg' for one phase."""
    if not p:
        return "–"
    return " · ".join(f"{sym} {num(p.get(f), d, u)}" for f, sym, u, d in PARAM_COLUMNS)


def identity_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """The identity table of the report (label, value)."""
    p, s = r["patient"], r["session"]
    body = ", ".join(
        x
        for x in (
            num(p.get("body_mass_kg"), 1, "kg") if p.get("body_mass_kg") else "",
            num(p.get("height_m"), 2, "m") if p.get("height_m") else "",
            f"{p['side']} side" if p.get("side") else "",
            num(p.get("cadence_steps_per_min"), 0, "steps/min")
            if p.get("cadence_steps_per_min")
            else "",
        )
        if x
    )
    v = r.get("visit")
    visit = " · ".join(x for x in (v["visit_date"], v["clinician"], v["reason"]) if x) if v else "–"
    return [
        ("Patient", f"{p['name']}" + (f" ({body})" if body else "")),
        ("Visit", visit),
        ("Session", s["id"]),
        ("Date", when(s.get("started_at") or s["created_at"])),
        ("Duration", duration(r["duration_s"])),
        ("Plant", r["plant_text"]),
        *([("Start", r["start_text"])] if r.get("start_text") else []),
        ("Mode", str(r["mode"]).replace("_", " ")),
        ("Run by", f"{r['started_by']} (created by {s['created_by']})"),
        (
            "Outcome",
            f"{s['state']}"
            + (f": {s['reason']}" if s.get("reason") else "")
            + f" after {r['n_updates']} impedance updates",
        ),
        ("Left on the knee", r["knee_left_on"]["text"]),
    ]


def _errors(peak_deg: Any, time_pct: Any) -> str:
    return f"{num(peak_deg, 1, 'deg')} / {num(time_pct, 1, '%')}"


def phase_rows(r: dict[str, Any]) -> list[list[str]]:
    """The per-phase table: errors at start and end, target, updates to success, policy."""
    rows = [
        [
            "Phase",
            "Start: peak / time error",
            "End: peak / time error",
            "Against target",
            "Updates to success",
            "Policy updates",
        ]
    ]
    for ph in r["phases"]:
        rows.append(
            [
                f"{ph['phase']} ({ph['name']})",
                _errors(ph["first_peak_error_deg"], ph["first_time_error_pct"]),
                _errors(ph["peak_error_deg"], ph["time_error_pct"]),
                ph["target_text"] if ph["tuned"] else "not tuned",
                str(ph["updates_to_success"]) if ph["updates_to_success"] else "not reached",
                str(ph["policy_updates"]),
            ]
        )
    return rows


def param_rows(r: dict[str, Any]) -> list[list[str]]:
    """Initial -> on the knee (what the plant reported it was left on) K, θe, C per phase,
    units in the heading."""
    rows = [["Phase", *[f"{sym} initial → on the knee ({u})" for _, sym, u, _ in PARAM_COLUMNS]]]
    for ph in r["phases"]:
        cells = [f"{ph['phase']} ({ph['name']})"]
        for f, _, _, d in PARAM_COLUMNS:
            a, b = (ph["initial"] or {}).get(f), (ph["final"] or {}).get(f)
            cells.append(f"{num(a, d)} → {num(b, d)}")
        rows.append(cells)
    return rows


def action_rows(r: dict[str, Any]) -> list[list[str]]:
    rows = [["When", "Who", "What"]] + [
        [when(a["when"]), a["who"], a["text"]] for a in r["actions"]
    ]
    if len(rows) == 1:
        rows.append(["–", "–", "no clinician action recorded"])
    return rows


def target_rows(r: dict[str, Any]) -> list[list[str]]:
    """The session's target per phase (as the tuner used it last) and who set it."""
    rows = [["Phase", "Peak (deg)", "Timing (% of cycle)", "From the normative"]]
    for t in r["curve"]["targets"]:
        rows.append(
            [
                t["phase"],
                f"{t['peak_angle_deg']:.1f} ± {t['peak_tol_deg']:.1f}",
                f"{t['peak_time_pct']:.1f} ± {t['time_tol_pct']:.1f}",
                f"{t['peak_offset_deg']:+.1f} deg, {t['timing_offset_pct']:+.1f} %",
            ]
        )
    return rows


def clinical_rows(r: dict[str, Any]) -> list[list[str]]:
    """The clinical record (label, value), or one row saying none is recorded."""
    rows = [[a, b] for a, b in r["clinical"]]
    return rows or [["Clinical record", "not recorded: add it under Edit patient"]]


def not_modelled_text(r: dict[str, Any]) -> str:
    """Which recorded clinical fields the simulated walker does not model ('' if none)."""
    if not r["not_modelled"]:
        return ""
    return (
        "The simulated walker uses body mass, height, side and cadence; it does not model "
        + ", ".join(r["not_modelled"])
        + "."
    )


def left_on_rows(r: dict[str, Any]) -> list[list[str]]:
    """Per phase the parameters the knee was left on (units in the heading)."""
    knee = r["knee_left_on"]["params"] or {}
    rows = [["Phase", *[f"{sym} ({u})" for _, sym, u, _ in PARAM_COLUMNS]]]
    for ph in r["phases"]:
        values = knee.get(ph["phase"]) or {}
        rows.append(
            [f"{ph['phase']} ({ph['name']})"]
            + [num(values.get(f), d) for f, _, _, d in PARAM_COLUMNS]
        )
    return rows


def target_source(r: dict[str, Any]) -> str:
    """One sentence: the normative target, or the latest revision with who set it and why."""
    h = r.get("target_history") or []
    if not h:
        return "The normative target (no change during this session)."
    last = h[-1]
    pref = f' Patient: "{last["preference"]}".' if last.get("preference") else ""
    return (
        f"Revision {last['revision']} ({last['source']}), set by {last['author']} "
        f"{when(last['created_at'])}: {last['reason']}.{pref}"
    )


_SYMBOL = {f: (sym, u, d) for f, sym, u, d in PARAM_COLUMNS}


def limit_rows(r: dict[str, Any]) -> list[list[str]]:
    """Parameters that reached or came near a bound of the plant."""
    if r["limit_history"] is None:
        return [["Limits", "the device's bounds are not stored with the session: not checked"]]
    rows = [["Phase", "Parameter", "Bound", "Reached", "First at update", "Final value"]]
    for x in r["limit_history"]:
        sym, u, d = _SYMBOL[x["param"]]
        lo, hi = x["range"]
        rows.append(
            [
                x["phase"],
                f"{sym} ({u})",
                f"{x['side']} {num(x['bound'], d)} of [{num(lo, d)}, {num(hi, d)}]",
                ("at the bound" if x["reached"] else "near it") + f" in {x['sets']} set(s)",
                str(x["first_update"]),
                num(x["final_value"], d)
                + (" (ends at or near the bound)" if x["ends_there"] else ""),
            ]
        )
    if len(rows) == 1:
        return [["Limits", "no parameter reached or came near a bound of the plant"]]
    return rows


def decision_rows(r: dict[str, Any]) -> list[list[str]]:
    """Every set of values approved, edited, typed or rejected, with the values."""
    rows = [["When", "Who", "Decision", "Values (K Nm/deg · θe deg · C Nm s/deg)"]]
    for x in r["decisions"]:
        lines = [f"{p}: {params_text(v)}" for p, v in x["params"].items()]
        if x["what"] in ("edited and approved", "rejected") and x["proposed"]:
            verb = "proposed" if x["what"] == "edited and approved" else "refused"
            lines += [f"{verb} {p}: {params_text(v)}" for p, v in x["proposed"].items()]
        rows.append([when(x["when"]), x["who"], f"{x['what']} (update {x['update_index']})",
                     "\n".join(lines)])  # fmt: skip
    if len(rows) == 1:
        rows.append(["–", "–", "–", "no values approved, edited, typed or rejected"])
    return rows


def gvs_text(r: dict[str, Any]) -> str:
    """The session's knee GVS against the band, one sentence."""
    g = r["gvs"]
    if g["gvs_deg"] is None:
        return "Knee Gait Variable Score: no cycle walked."
    inside = "inside" if g["gvs_deg"] <= g["band_gvs_deg"] else "outside"
    return (
        f"Knee Gait Variable Score at the end: {num(g['gvs_deg'], 1, 'deg')} "
        f"({inside} the normative band, {num(g['band_gvs_deg'], 1, 'deg')})."
    )


def visit_rows(r: dict[str, Any]) -> list[list[str]]:
    """The patient's visits over time with the knee GVS of each."""
    rows = [["Visit", "Clinician · reason", "Sessions", "Updates", "Outcome", "Knee GVS (band)"]]
    for i, v in enumerate(r["visits"], 1):
        here = " (this session)" if r["session"]["id"] in v["sessions"] else ""
        outcome = "success" if v["succeeded"] else "not reached"
        if v["carried_forward"]:
            outcome = "nothing walked: previous settings carried forward"
        gvs = num(v["gvs_deg"], 1, "deg")
        band = num(v["band_gvs_deg"], 1, "deg")
        rows.append(
            [
                f"{i}: {v['visit_date']}{here}",
                " · ".join(x for x in (v["clinician"], v["reason"]) if x),
                str(len(v["sessions"])),
                str(v["updates"]),
                outcome,
                f"{gvs} ({band})",
            ]
        )
    return rows
