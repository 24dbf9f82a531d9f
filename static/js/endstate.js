// @ts-check
// The end of a session said plainly (docs/dev/app.md "End states"): a banner naming what the knee
// holds now (the plant's report: knee_params), for success, a stop, a failure (the phase and
// feature that blocked it, the likely cause, what to try) and an emergency stop (before and
// after its release), with every parameter at or near its limit flagged.
import { h, sameParams, paramText, limitText, peakText, timingText, PHASES, PARAM_LABELS, TERMS } from "./dom.js";

// What usually keeps a phase's feature out of target, and what to try; keyed by phase, the
// feature (peak, timing) and the error's sign (+: above / late, -: below / early). The
// adjustments named are those of "Adjust in clinical terms" (app/clinic/adjust.py).
const HINTS = {
  "STF.peak.+": ["stance is too soft: the knee gives too much under load",
    "“Stiffer stance” or “Less stance flexion”; check the heel of the foot and the socket's flexion"],
  "STF.peak.-": ["stance is too stiff: the knee barely yields at loading",
    "“Softer stance” or “More stance flexion”"],
  "STF.timing.+": ["stance flexion peaks late: the knee yields slowly", "“Softer stance”; check the walking speed"],
  "STF.timing.-": ["stance flexion peaks early", "“Stiffer stance”; check the walking speed"],
  "STE.peak.+": ["the knee does not straighten in mid-stance",
    "“Stiffer stance”; check the alignment (a flexed socket keeps the knee bent)"],
  "STE.peak.-": ["the knee straightens too far in mid-stance", "“Softer stance”; check the alignment"],
  "STE.timing.+": ["the knee straightens late in stance", "“Stiffer stance”; check the walking speed"],
  "STE.timing.-": ["the knee straightens early in stance", "“Softer stance”"],
  "SWF.peak.+": ["too much heel rise in swing", "“Less heel rise”"],
  "SWF.peak.-": ["too little knee flexion in swing: a risk of toe catch",
    "“More heel rise”; check the toe clearance and the walking speed"],
  "SWF.timing.+": ["swing flexion peaks late", "“More heel rise”; check the walking speed"],
  "SWF.timing.-": ["swing flexion peaks early", "“Less heel rise”"],
  "SWE.peak.+": ["the knee does not reach full extension before heel strike", "“Faster swing extension”"],
  "SWE.peak.-": ["the knee extends past the target at the end of swing: a hard terminal impact",
    "“Softer terminal impact”"],
  "SWE.timing.+": ["swing extension comes late", "“Faster swing extension”"],
  "SWE.timing.-": ["swing extension comes early for this walker: often a slower walk than the target curve",
    "“Slower swing extension”, or a target curve for a slower walking speed"],
};

// The phases that kept a session from success: each out-of-target feature with its text,
// likely cause and what to try. phases: the last update's per-phase results.
export function blockers(phases) {
  const out = [];
  for (const ph of PHASES) {
    const p = phases[ph];
    if (!p || p.status === "success" || p.status === "fixed" || p.in_target) continue;
    const peakOver = Math.abs(p.peak_error_deg ?? 0) - TERMS.target.peak_deg;
    const timeOver = Math.abs(p.time_error_pct ?? 0) - TERMS.target.duration_pct;
    for (const [feature, over, err] of [["peak", peakOver, p.peak_error_deg], ["timing", timeOver, p.time_error_pct]]) {
      if (!(over > 0)) continue;
      const [cause, tryText] = HINTS[`${ph}.${feature}.${err > 0 ? "+" : "-"}`];
      const text = feature === "peak" ? peakText(ph, err, over) : timingText(ph, err, over);
      out.push({ phase: ph, feature, text, cause, tryText });
    }
    if (!out.some((b) => b.phase === ph)) {
      out.push({ phase: ph, feature: "consistency", cause: "in target too rarely (fewer than 8 of the last 10 updates)",
        tryText: "a steadier walk (rest, then walk at an even pace), or a new session from these parameters" });
    }
  }
  return out;
}

// Every parameter of params at or near its limit: [{phase, name, value, text, range}].
export function limitsReached(params, bounds) {
  const out = [];
  for (const ph of PHASES) for (const n of Object.keys(PARAM_LABELS)) {
    const v = params && params[ph] ? params[ph][n] : undefined;
    const range = bounds[ph] && bounds[ph][n];
    const text = range ? limitText(v, range) : null;
    if (text) out.push({ phase: ph, name: n, value: v, text, range });
  }
  return out;
}

function paramsTable(id, params, bounds) {
  return h("table", { class: "grid compact", id }, h("thead", {}, h("tr", {}, h("th", {}, ""),
    ...Object.values(PARAM_LABELS).map((l) => h("th", {}, l)))),
  h("tbody", {}, PHASES.map((ph) => h("tr", {}, h("th", {}, ph), ...Object.keys(PARAM_LABELS).map((n) => {
    const flag = limitText(params[ph][n], bounds[ph][n]);
    return h("td", { class: flag ? "at-limit" : "", title: flag ? `${flag} [${bounds[ph][n].join(", ")}]` : "" },
      paramText(n, params[ph][n]), flag ? h("div", { class: "limit-flag" }, flag) : null);
  })))));
}

function limitList(id, lead, params, bounds) {
  const hits = limitsReached(params, bounds);
  if (!hits.length) return null;
  return h("p", { class: "warn-text", id }, lead, hits.map((x) =>
    `${x.phase} ${PARAM_LABELS[x.name]} ${paramText(x.name, x.value)} (${x.text} of [${x.range.join(", ")}])`).join("; "),
  ". The tuner cannot go further there: a change outside the knee (alignment, foot, socket) may be needed.");
}

// The end-state box. render(s) with s = {state, updateIndex, phases (last update),
// tuned (last tuned parameters), knee (the plant's report of what it holds), safeSet,
// latched, patientId}; nothing is shown while the session runs.
export function endStateBox(bounds) {
  const el = h("section", { id: "end-state", class: "end-state", hidden: true, role: "status" });
  function render(s) {
    if (!["succeeded", "stopped", "failed", "estopped"].includes(s.state)) { el.hidden = true; return; }
    const knee = s.knee || s.tuned;
    const onSafe = sameParams(knee, s.safeSet);
    const holds = knee ? h("div", { class: "scroll-x" }, paramsTable("end-params", knee, bounds)) : null;
    const kneeLine = knee ? (onSafe ? "The knee is on its safe set:" : "The knee holds:") : "What the knee holds is not known here.";
    const next = h("a", { class: "button", href: `#/patients/${s.patientId}`, id: "end-next" }, "Go to the patient to start a new session");
    let cls = "end-ok";
    let title;
    let lines = [];
    if (s.state === "succeeded") {
      title = sameParams(knee, s.tuned) ? "Tuning done: these settings are now on the knee"
        : onSafe ? "Tuning done, but the knee is on its safe set, not on the tuned settings"
          : "Tuning done: the knee holds the settings below";
      lines = [h("p", {}, `Every tuned phase reached its target after ${s.updateIndex} updates. ${kneeLine}`)];
    } else if (s.state === "stopped") {
      cls = "end-info";
      title = "Session stopped";
      lines = [h("p", {}, `Stopped after ${s.updateIndex} updates. ${kneeLine}`)];
    } else if (s.state === "failed") {
      cls = "end-fail";
      title = `Tuning ended without success after ${s.updateIndex} updates`;
      const bl = blockers(s.phases || {});
      lines = [h("ul", { id: "end-blockers" }, bl.map((b) => h("li", {},
        h("b", {}, `${b.phase} (${TERMS.phase_names[b.phase] || ""}), ${b.feature}: `),
        b.text ? `${b.text}. ` : "",
        `Likely cause: ${b.cause}. Try: ${b.tryText}.`))),
      h("p", {}, "Next: apply the suggested adjustment in a new session that starts from this one "
        + "(the patient page, “Start from this”), or allow more tuning steps."),
      h("p", {}, kneeLine)];
    } else if (s.latched) {
      cls = "end-fail";
      title = "Emergency stop: the knee is latched";
      lines = [h("p", {}, "The knee holds its safe set and does not walk. When the patient is safe, "
        + "press “Release emergency stop…” under the button. The session has ended: tuning needs a new session.")];
    } else {
      cls = "end-info";
      title = "Emergency stop released: this session has ended";
      lines = [h("p", {}, "To tune again, start a new session (it can start from this one's parameters)."),
        h("p", {}, kneeLine)];
    }
    el.className = `end-state ${cls}`;
    const tunedLimits = s.tuned ? limitList("end-limits", "The tuned set ends at or near a limit: ", s.tuned, bounds) : null;
    const kneeLimits = knee && !sameParams(knee, s.tuned)
      ? limitList("end-knee-limits", "What the knee holds is at or near a limit: ", knee, bounds) : null;
    // the set the tuner reached, beside what the knee holds when they differ
    const tunedTable = knee && s.tuned && !sameParams(knee, s.tuned) && s.state !== "estopped"
      ? h("div", { class: "scroll-x" }, h("p", {}, "The tuner's last settings (not on the knee):"),
        paramsTable("end-tuned", s.tuned, bounds)) : null;
    el.replaceChildren(...[h("h2", {}, title), ...lines, holds, tunedTable, tunedLimits, kneeLimits,
      s.latched ? null : h("div", { class: "form-actions" }, next)].filter(Boolean));
    el.dataset.state = s.state;
    el.hidden = false;
  }
  return { el, render };
}
