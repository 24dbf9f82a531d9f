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
    return [
        ("Patient", f"{p['name']}" + (f" ({body})" if body else "")),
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
        ("Left on the knee", (r.get("knee") or {}).get("text") or "not reported"),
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


def limits_line(r: dict[str, Any]) -> str:
    """The final parameters at or near a bound, in one line (the tuner could go no further
    there), or that none is."""
    lim = r.get("limits") or []
    if not lim:
        return "Limits reached: none (every final parameter is inside its range)."
    return "Limits reached: " + "; ".join(lim) + "."
