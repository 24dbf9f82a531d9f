// @ts-check
// The clinician's target of a session (docs/dev/app.md "The clinician's target"): per phase the
// peak and timing the tuner aims at, with their tolerances, editable within the clinical
// limits with a reason (and the patient's own words), every revision listed (who, when, why);
// and the out-of-reach diagnosis (docs/research/tuning.md "Out of reach") with its two choices: accept
// the achievable value as the target, or stop the session. refresh() is called on load and on
// every `target` message and `out_of_reach` event, so every open tab shows the same target,
// and it redraws the knee plot's boxes from the same numbers the tuner uses.
import { api, describe } from "./api.js";
import { h, fmt, when, toast, ask, PHASES } from "./dom.js";

// editable fields: [key in the API, label, factor from the API unit to the one shown, unit]
/** @type {Array<[string, string, number, string]>} field, label, display factor, unit */
const FIELDS = [
  ["peak_offset_deg", "peak offset", 1, "deg"],
  ["timing_offset_frac", "timing offset", 100, "% of cycle"],
  ["peak_tol_deg", "peak ±", 1, "deg"],
  ["timing_tol_frac", "timing ±", 100, "% of cycle"],
];

export function targetPanel(sid, fixedPhases = []) {
  let knee = null; // the knee plot, bound once drawn
  const table = h("tbody", { id: "target-rows" });
  const history = h("ol", { class: "notes", id: "target-history" });
  const reach = h("div", { id: "target-reach" });
  const reason = h("input", { id: "target-reason", maxlength: 500,
    placeholder: "why (clinical reason)" });
  const preference = h("input", { id: "target-preference", maxlength: 500,
    placeholder: "the patient's own words, e.g. \"swing feels slow\" (optional)" });
  const inputs = {};
  let view = null;
  const save = h("button", { class: "primary", id: "btn-target-save", onclick: async () => {
    if (!reason.value.trim()) { toast("Say why the target changes"); reason.focus(); return; }
    const target = {};
    for (const p of PHASES) {
      target[p] = {};
      for (const [k, , f] of FIELDS) target[p][k] = Number(inputs[p][k].value) / f;
    }
    try {
      await api("PUT", `/api/sessions/${sid}/target`,
        { target, reason: reason.value, preference: preference.value.trim() || null });
      reason.value = ""; preference.value = "";
      toast("Target saved: the tuner uses it from the next update", "ok");
      await refresh();
    } catch (e) { toast(describe(e)); }
  } }, "Save target");
  // Symmetry with the sound side: the server measures the sound knee on the session's recent
  // cycles and stores it as an audited revision (source "symmetry"); the reason field, when
  // filled, is appended as the clinician's note. A plant without sound-side sensing answers 409.
  const symmetry = h("button", { id: "btn-target-symmetry", onclick: async () => {
    try {
      const v = await api("POST", `/api/sessions/${sid}/target/symmetry`,
        { note: reason.value.trim().slice(0, 200) });
      reason.value = "";
      const clipped = v.symmetry.clipped;
      toast(`Target set to match the sound side (${v.symmetry.n_cycles} sound cycles)`
        + (clipped.length ? `; clipped to the clinical limits: ${clipped.join(", ")}` : ""), "ok");
      await refresh();
    } catch (e) { toast(describe(e)); }
  } }, "Match the sound side");
  const el = h("details", { class: "card", id: "target" },
    h("summary", {}, "Target ", h("span", { class: "muted small", id: "target-revision" })),
    reach,
    h("table", { class: "grid compact" }, h("thead", {}, h("tr", {}, h("th", {}, "Phase"),
      h("th", {}, "Peak (deg)"), h("th", {}, "Timing (% of cycle)"),
      ...FIELDS.map(([, label, , unit]) => h("th", {}, `${label} (${unit})`)))), table),
    h("p", { class: "muted small", id: "target-limits" }),
    reason, preference, h("div", { class: "form-actions" }, save, symmetry),
    h("h3", {}, "Changes"), history);

  function row(p) {
    const fixed = fixedPhases.includes(p.phase);
    inputs[p.phase] = {};
    const cells = FIELDS.map(([k, , f]) => {
      const lim = view.limits[k];
      const inp = h("input", { type: "number", step: "0.1", class: "narrow",
        id: `target-${p.phase}-${k}`, min: lim.low * f, max: lim.high * f,
        value: String(Math.round(view.target[p.phase][k] * f * 100) / 100), disabled: fixed });
      inputs[p.phase][k] = inp;
      return h("td", {}, inp);
    });
    return h("tr", { dataset: { phase: p.phase } }, h("td", {}, p.phase),
      h("td", {}, fixed ? "harmonic band" : `${fmt(p.peak_angle_deg, 1)} ± ${fmt(p.peak_tol_deg, 1)}`),
      h("td", {}, fixed ? "–" : `${fmt(p.peak_time_pct, 1)} ± ${fmt(p.time_tol_pct, 1)}`), ...cells);
  }
  function showReach(d) {
    if (!d || d.target_revision !== view.revision) { reach.replaceChildren(); return; }
    const items = d.unreachable.map((b) => h("li", {},
      `${b.phase} ${b.feature}: target ${fmt(b.target, 1)} ${b.unit}, nearest achievable `
      + `${fmt(b.achievable, 1)} ${b.unit} (${b.direction})`));
    const accept = h("button", { class: "primary", id: "btn-accept-achievable", onclick: async () => {
      const why = reason.value.trim() || "accepted the achievable value: out of reach";
      try {
        await api("POST", `/api/sessions/${sid}/target/accept-achievable`, { reason: why });
        toast("Achievable value accepted as the target", "ok");
        await refresh();
      } catch (e) { toast(describe(e)); }
    } }, "Accept the achievable value as the target");
    const stop = h("button", { id: "btn-reach-stop", onclick: async () => {
      const ok = await ask("Stop the session?", "The knee keeps the parameters in force.",
        [{ label: "Stop", value: "stop", cls: "danger" }, { label: "Cancel", value: null }]);
      if (!ok) return;
      try { await api("POST", `/api/sessions/${sid}/stop`); } catch (e) { toast(describe(e)); }
    } }, "Stop the session");
    reach.replaceChildren(h("div", { class: "banner warn", id: "out-of-reach" },
      h("strong", {}, `Out of reach (found at update ${d.diagnosed_at_update})`), h("ul", {}, items),
      h("p", {}, `Likely cause: ${d.explanation}.`), h("div", { class: "form-actions" }, accept, stop)));
    el.open = true;
  }
  async function refresh() {
    try {
      view = await api("GET", `/api/sessions/${sid}/target`);
    } catch (e) { toast(describe(e)); return; }
    el.querySelector("#target-revision").textContent = view.is_default
      ? "(normative)" : `(revision ${view.revision})`;
    table.replaceChildren(...view.phases.map(row));
    el.querySelector("#target-limits").textContent = "Clinical limits: " + FIELDS.map(([k, label, f, unit]) =>
      `${label} ${fmt(view.limits[k].low * f, 1)} to ${fmt(view.limits[k].high * f, 1)} ${unit}`).join("; ");
    history.replaceChildren(...view.history.slice().reverse().map((r) => h("li", {},
      h("div", { class: "muted small" }, `revision ${r.revision} · ${r.source} · ${r.author} · ${when(r.created_at)}`),
      h("div", {}, r.reason + (r.preference ? ` (patient: "${r.preference}")` : "")))));
    if (!view.history.length) history.append(h("li", { class: "muted" }, "The normative target; no change yet."));
    showReach(view.out_of_reach);
    if (knee) knee.setTargets(view.phases);
  }
  function bind(plot) { knee = plot; if (view) knee.setTargets(view.phases); }
  return { el, refresh, bind };
}
