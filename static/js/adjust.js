// @ts-check
// Adjustments in clinical terms (app/clinic/adjust.py): pick one (more stance flexion, a
// stiffer stance, ...), preview the 12 parameters it gives inside the bounds, then apply them
// through the ordinary override (PUT /api/sessions/{id}/override). Kept apart from the raw
// override editor, which the clinician can still use for exact values.
import { api, describe } from "./api.js";
import { h, fmt, toast, PARAM_LABELS, DIGITS } from "./dom.js";

/** @param {string} sid @param {Record<string, any>} catalog */
export function adjustPanel(sid, catalog) {
  const choice = h("select", { id: "adjust-name", name: "adjustment" },
    catalog.adjustments.map((a) => h("option", { value: a.name, title: a.explanation }, a.label)));
  const steps = h("select", { id: "adjust-steps", name: "steps" },
    [1, 2, 3].map((n) => h("option", { value: n }, n === 1 ? "1 step" : `${n} steps`)));
  const what = h("p", { class: "muted small", id: "adjust-what" });
  const out = h("div", { id: "adjust-preview" });
  const describeChoice = () => {
    const a = catalog.adjustments.find((x) => x.name === choice.value);
    what.textContent = `${a.explanation}. Per step: ${a.changes.join(", ")}.`;
    out.replaceChildren();
  };
  choice.addEventListener("change", describeChoice);
  steps.addEventListener("change", () => out.replaceChildren());
  let previewed = null;
  const preview = h("button", { id: "btn-adjust-preview", onclick: async () => {
    try {
      previewed = await api("POST", `/api/sessions/${sid}/adjustments/preview`,
        { name: choice.value, steps: Number(steps.value) });
      render(previewed);
    } catch (e) { toast(describe(e)); }
  } }, "Preview");
  function render(p) {
    const rows = p.differences.map((d) => h("tr", {}, h("td", {}, d.phase),
      h("td", {}, PARAM_LABELS[d.param]),
      h("td", {}, `${fmt(d.current, DIGITS[d.param])} → ${fmt(d.result, DIGITS[d.param])}`)));
    const apply = h("button", { class: "primary", id: "btn-adjust-apply", disabled: p.no_change,
      onclick: async () => {
        try {
          await api("PUT", `/api/sessions/${sid}/override`, { params: p.params });
          toast(`${p.adjustment.label} applied`, "ok");
          out.replaceChildren(h("p", { class: "ok-text", id: "adjust-done" },
            `${p.adjustment.label} applied (${p.steps} step${p.steps > 1 ? "s" : ""}).`));
        } catch (e) { toast(describe(e)); }
      } }, "Apply these values");
    out.replaceChildren(
      p.no_change ? h("p", { class: "muted" }, "Nothing would change: the values are at their bounds.")
        : h("table", { class: "grid compact", id: "adjust-table" }, h("thead", {}, h("tr", {},
          h("th", {}, "Phase"), h("th", {}, "Parameter"), h("th", {}, "Now → after"))), h("tbody", {}, rows)),
      ...p.clamped.map((c) => h("p", { class: "warn-text small" }, `${c} (the plant's limit)`)),
      h("div", { class: "form-actions" }, apply,
        h("button", { class: "ghost", onclick: () => out.replaceChildren() }, "Discard")));
  }
  describeChoice();
  const el = h("details", { class: "card", id: "adjust" },
    h("summary", {}, "Adjust in clinical terms"),
    h("div", { class: "fields" }, h("label", {}, "Adjustment", choice), h("label", {}, "Size", steps), preview),
    what, out);
  return { el };
}
