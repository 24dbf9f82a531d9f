// @ts-check
// Manual override of the 12 parameters. Live updates refresh only the fields the clinician
// has not edited; an empty or non-numeric field is an error on that field (never 0); Apply
// first shows current -> new with the change and the bounds, and asks for an explicit
// confirmation when a change exceeds LARGE_FRACTION of its allowed range. Values are shown at
// display resolution (dom.js DIGITS); a field the clinician has not edited sends the exact
// value in force, so an untouched field is never a change.
import { api, describe } from "./api.js";
import { h, fmt, toast, paramText, limitText, PHASES, PARAM_LABELS } from "./dom.js";
import { readNumber, markField } from "./fields.js";

export const LARGE_FRACTION = 0.25;

/**
 * @param {string} sid
 * @param {Record<string, any>} catalog
 * @param {Record<string, any> | null | undefined} initial the parameters shown first
 * @param {{onApplied?: (params: Record<string, any>) => void}} [options]
 */
export function overrideEditor(sid, catalog, initial, { onApplied } = {}) {
  const inputs = {};
  const nowNotes = {};
  const dirty = new Set();
  let current = initial || catalog.start_params; // the parameters in force at the knee
  const key = (ph, n) => `${ph}.${n}`;
  const rows = PHASES.map((ph) => h("tr", {}, h("th", {}, ph), ...catalog.param_names.map((n) => {
    const [lo, hi] = catalog.bounds[ph][n];
    const inp = h("input", { type: "text", inputmode: "decimal", class: "num",
      name: `ov.${ph}.${n}`, title: `allowed [${lo}, ${hi}]`, autocomplete: "off",
      value: paramText(n, current[ph][n]) });
    inp.addEventListener("input", () => { dirty.add(key(ph, n)); inp.classList.add("edited"); markField(inp, null); });
    inputs[key(ph, n)] = inp;
    nowNotes[key(ph, n)] = h("span", { class: "now" }, `now ${paramText(n, current[ph][n])}`);
    return h("td", {}, inp, h("div", { class: "bounds" }, `[${lo}, ${hi}] · `, nowNotes[key(ph, n)]));
  })));
  const table = h("table", { class: "grid compact" }, h("thead", {}, h("tr", {}, h("th", {}, ""),
    ...catalog.param_names.map((n) => h("th", {}, PARAM_LABELS[n])))), h("tbody", {}, rows));
  const err = h("p", { class: "error", id: "override-error", hidden: true });
  const dialog = h("div", { class: "confirm-box", id: "override-confirm", hidden: true });
  const applyBtn = h("button", { class: "primary", id: "btn-override", onclick: () => review() },
    "Review and apply override…");
  const resetBtn = h("button", { id: "btn-override-reset", onclick: () => { dirty.clear(); setLive(current); } },
    "Discard my edits");
  const el = h("details", { class: "card", id: "override" },
    h("summary", {}, "Manual override of the 12 parameters"), table, err,
    h("div", { class: "form-actions" }, applyBtn, resetBtn), dialog);

  function setLive(params) {
    if (!params) return;
    current = params;
    for (const ph of PHASES) for (const n of catalog.param_names) {
      if (!params[ph]) continue;
      const k = key(ph, n);
      nowNotes[k].textContent = `now ${paramText(n, params[ph][n])}`;
      if (!dirty.has(k)) { inputs[k].value = paramText(n, params[ph][n]); inputs[k].classList.remove("edited"); }
    }
  }

  function read() {
    const out = {};
    const bad = [];
    for (const ph of PHASES) {
      out[ph] = {};
      for (const n of catalog.param_names) {
        const [lo, hi] = catalog.bounds[ph][n];
        if (!dirty.has(key(ph, n)) && current[ph]) { out[ph][n] = current[ph][n]; continue; }
        const r = readNumber(inputs[key(ph, n)], { min: lo, max: hi });
        if (r.ok) out[ph][n] = r.value; else bad.push(`${ph} ${PARAM_LABELS[n]}: ${r.error}`);
      }
    }
    return { params: out, bad };
  }

  function review() {
    const { params, bad } = read();
    if (bad.length) {
      err.textContent = `Not applied: ${bad.join("; ")}`;
      err.hidden = false;
      dialog.hidden = true;
      return;
    }
    err.hidden = true;
    const changes = [];
    let large = false;
    for (const ph of PHASES) for (const n of catalog.param_names) {
      const [lo, hi] = catalog.bounds[ph][n];
      const was = current[ph][n];
      const next = params[ph][n];
      if (next === was) continue;
      const frac = hi > lo ? Math.abs(next - was) / (hi - lo) : 0;
      const isLarge = frac > LARGE_FRACTION;
      large = large || isLarge;
      changes.push(h("tr", { class: isLarge ? "large" : "" }, h("td", {}, ph), h("td", {}, PARAM_LABELS[n]),
        h("td", {}, paramText(n, was)), h("td", {}, "→"), h("td", { class: "new" }, String(next)),
        h("td", {}, `${next - was > 0 ? "+" : ""}${fmt(next - was, 4)} (${fmt(100 * frac, 1)} % of range)`),
        h("td", { class: "bounds" }, `[${lo}, ${hi}]`, limitText(next, [lo, hi])
          ? h("div", { class: "limit-flag" }, limitText(next, [lo, hi])) : null)));
    }
    if (!changes.length) { toast("Nothing changed: every field equals the parameters in force", "ok"); return; }
    const ok = h("input", { type: "checkbox", id: "override-large-ok" });
    const confirmBtn = h("button", { class: "primary", id: "btn-override-confirm", disabled: large,
      onclick: () => send(params) }, "Apply to the knee");
    ok.addEventListener("change", () => { confirmBtn.disabled = !ok.checked; });
    dialog.replaceChildren(
      h("b", {}, "Apply these parameters now?"),
      h("table", { class: "grid compact" }, h("thead", {}, h("tr", {}, ...["Phase", "Parameter", "Current", "",
        "New", "Change", "Allowed"].map((t) => h("th", {}, t)))), h("tbody", {}, changes)),
      large ? h("label", { class: "check warn" }, ok,
        `Some changes exceed ${LARGE_FRACTION * 100} % of their range (highlighted): I confirm them`) : null,
      h("div", { class: "form-actions" }, confirmBtn,
        h("button", { id: "btn-override-cancel", onclick: () => { dialog.hidden = true; } }, "Cancel")));
    dialog.hidden = false;
  }

  async function send(params) {
    try {
      await api("PUT", `/api/sessions/${sid}/override`, { params });
      dialog.hidden = true;
      dirty.clear();
      setLive(params);
      toast("Override applied", "ok");
      if (onApplied) onApplied(params);
    } catch (e) { err.textContent = describe(e); err.hidden = false; toast(describe(e)); }
  }

  return { el, setLive, dirty, current: () => current };
}
