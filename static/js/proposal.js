// @ts-check
// The proposal of approve mode, explained (app/clinic/explain.py): per phase the current and
// proposed K / θe / C with the change and units and the error that drives it (peak or
// timing). The tuner's internals (the learned Q's predicted decrease of the cost-to-go,
// learning or deployed) sit behind the "Engineering" disclosure. The clinician approves,
// rejects or edits it before it is applied; the edit boxes hold the values at display resolution.
import { api, describe } from "./api.js";
import { h, fmt, toast, phaseLabel, paramText, PHASES, PARAM_LABELS, TERMS, DIGITS } from "./dom.js";

function signed(v, d) { return (v > 0 ? "+" : v < 0 ? "−" : "±") + Math.abs(v).toFixed(d); }

/** @param {string} sid @param {Record<string, any>} catalog */
export function proposalPanel(sid, catalog) {
  const el = h("section", { class: "proposed", id: "proposed", hidden: true,
    "aria-live": "polite" });
  let current = null;

  async function decide(path, body) {
    try { await api("POST", `/api/sessions/${sid}/${path}`, body); show(null); } catch (e) {
      toast(describe(e));
      // decided already (another tab) or replaced: show what waits now, not the stale one
      if (e.status === 409 && e.problem.field === "proposed") {
        try { show((await api("GET", `/api/sessions/${sid}`)).proposal || null); } catch { /* toast shown */ }
      }
    }
  }

  function driverText(e) {
    if (e.driver === "none") return ["in target: nothing to correct"];
    const pe = typeof e.peak_error_deg === "number" ? `${signed(e.peak_error_deg, 1)} deg` : "–";
    const te = typeof e.time_error_pct === "number" ? `${signed(e.time_error_pct, 1)} %` : "–";
    return e.driver === "peak" ? [`peak error ${pe}`, h("div", { class: "muted small" }, `timing ${te}`)]
      : [`timing error ${te}`, h("div", { class: "muted small" }, `peak ${pe}`)];
  }
  function effectText(e) {
    if (!e.changed) return "no change";
    if (e.proposer === "session_model" || e.proposer === "best_set") return e.proposer_text;
    if (e.predicted_cost_decrease === null || e.predicted_cost_decrease === undefined) return "–";
    if (!e.learned) return "not learned yet: an exploring step";
    const d = e.predicted_cost_decrease;
    return d >= 0 ? `cost-to-go ${fmt(d, 3)} lower` : `cost-to-go ${fmt(-d, 3)} higher (exploration)`;
  }

  function editor(prop) {
    const inputs = {};
    const rows = PHASES.map((ph) => h("tr", {}, h("th", {}, ph), ...catalog.param_names.map((n) => {
      const [lo, hi] = catalog.bounds[ph][n];
      const inp = h("input", { type: "number", step: "any", min: lo, max: hi, class: "num",
        name: `edit.${ph}.${n}`, value: paramText(n, prop.params[ph][n]), title: `allowed [${lo}, ${hi}]` });
      inputs[`${ph}.${n}`] = inp;
      return h("td", {}, inp, h("div", { class: "bounds" }, `[${lo}, ${hi}]`));
    })));
    const apply = h("button", { class: "primary", id: "btn-approve-edited", onclick: () => {
      const params = {};
      for (const ph of PHASES) {
        params[ph] = {};
        for (const n of catalog.param_names) {
          const raw = inputs[`${ph}.${n}`].value;
          if (raw === "") { toast(`${ph} ${PARAM_LABELS[n]}: enter a value`); return; }
          // a box left as shown (rounded) keeps the proposal's own value
          const exact = prop.params[ph][n];
          params[ph][n] = raw === paramText(n, exact) ? exact : Number(raw);
        }
      }
      decide("approve", { params });
    } }, "Apply edited values");
    return h("div", { class: "scroll-x", id: "proposal-editor" }, h("table", { class: "grid compact" },
      h("thead", {}, h("tr", {}, h("th", {}, ""), ...catalog.param_names.map((n) => h("th", {}, PARAM_LABELS[n])))),
      h("tbody", {}, rows)), h("div", { class: "form-actions" }, apply,
      h("button", { class: "ghost", onclick: () => show(current) }, "Cancel edit")));
  }

  function show(prop) {
    current = prop;
    if (!prop) { el.hidden = true; el.replaceChildren(); return; }
    const rows = PHASES.map((ph) => {
      const e = prop.explanation[ph];
      const cells = e.params.map((p) => h("td", { class: p.change ? "changed" : "", dataset: { label: PARAM_LABELS[p.name] } },
        `${fmt(p.current, DIGITS[p.name])} → ${fmt(p.proposed, DIGITS[p.name])}`,
        h("div", { class: "muted small" }, p.change ? `${signed(p.change, DIGITS[p.name])} ${p.unit}` : "unchanged")));
      return h("tr", { id: `prop-${ph}` }, h("th", {}, phaseLabel(ph)),
        h("td", { class: "driver", dataset: { label: "Driven by" } }, ...driverText(e),
          h("div", { class: "muted small proposer" }, e.proposer_text || "")), ...cells);
    });
    const engRows = PHASES.map((ph) => {
      const e = prop.explanation[ph];
      return h("tr", {}, h("th", {}, ph),
        h("td", {}, h("span", { class: `badge status-${e.status}`, title: TERMS.status_text[e.status] || "" }, e.status)),
        h("td", { class: "effect" }, effectText(e)));
    });
    el.replaceChildren(
      h("div", { class: "prop-head" }, h("h2", {}, `Proposed change after update ${prop.update_index}: waiting for you`),
        h("div", { class: "form-actions" },
          h("button", { class: "primary", id: "btn-approve", onclick: () => decide("approve") }, "Approve"),
          h("button", { id: "btn-reject", onclick: () => decide("reject") }, "Reject"),
          h("button", { class: "ghost", id: "btn-edit-proposal", onclick: () => {
            el.querySelector("#proposal-editor")?.remove();
            el.append(editor(prop));
          } }, "Edit…"))),
      h("div", { class: "scroll-x" }, h("table", { class: "grid compact", id: "proposal-table" },
        h("thead", {}, h("tr", {}, ...["Phase", "Driven by", "K (Nm/deg)", "θe (deg)",
          "C (Nm s/deg)"].map((t) => h("th", {}, t)))),
        h("tbody", {}, rows))),
      h("details", { class: "eng", id: "proposal-engineering" }, h("summary", {}, "Engineering"),
        h("table", { class: "grid compact" }, h("thead", {}, h("tr", {}, ...["Phase", "Tuner status",
          "Expected effect (learned Q)"].map((t) => h("th", {}, t)))), h("tbody", {}, engRows)),
        h("p", { class: "muted small" }, "Expected effect: how much lower the learned Q rates the cost-to-go of "
          + "this change than keeping the current parameters (Q(x, 0) − Q(x, u)). Learning: the tuner "
          + "still explores and updates its policy; deployed: learning has stopped and the learned policy acts. "
          + "Session model: a linear model of all four phases' peak and timing errors over the 12 parameters, "
          + "fitted on this session's own updates, proposes the whole set when it predicts the errors lower.")));
    el.hidden = false;
  }
  return { el, show, get current() { return current; } };
}
