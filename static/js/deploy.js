// @ts-check
// What the knee keeps after a succeeded or stopped session (docs/dev/app.md "Deploying the
// result"): the tuned set, the best set seen or the starting set, each reviewed value by value
// before "Put on the knee". A panel in the page, never a modal: nothing covers the EMERGENCY STOP.
import { api, describe } from "./api.js";
import { h, toast, PHASES } from "./dom.js";

const DIGITS = { k_nm_per_deg: 3, theta_e_deg: 2, c_nms_per_deg: 4 };
const UNITS = { k_nm_per_deg: "Nm/deg", theta_e_deg: "deg", c_nms_per_deg: "Nm s/deg" };
const SYMBOL = { k_nm_per_deg: "K", theta_e_deg: "θe", c_nms_per_deg: "C" };
const NAMES = Object.keys(DIGITS);
const num = (v, n) => (typeof v === "number" ? v.toFixed(DIGITS[n]) : "–");

function valuesTable(params, knee) {
  const head = h("tr", {}, h("th", {}, "phase"),
    ...NAMES.map((n) => h("th", {}, `${SYMBOL[n]} (${UNITS[n]})`)));
  const rows = PHASES.map((p) => h("tr", {}, h("th", {}, p), ...NAMES.map((n) => {
    const v = params[p][n];
    const now = knee && knee[p] ? knee[p][n] : null;
    const same = now !== null && num(now, n) === num(v, n);
    return h("td", { class: same ? "" : "changed", title: now === null ? "" : `on the knee now: ${num(now, n)}` },
      num(v, n));
  })));
  return h("table", { class: "deploy-values" }, h("thead", {}, head), h("tbody", {}, ...rows));
}

// deployPanel(sid, onKnee): { el, offer() }. offer() loads the choices of an ended session and
// shows the panel when it can deploy; onKnee(params) gets what the plant reports it holds.
export function deployPanel(sid, onKnee) {
  const el = h("section", { class: "card deploy", id: "deploy", hidden: true,
    role: "region", "aria-label": "What the knee keeps" });
  let opts = null;

  function render() {
    const choices = opts.choices || {};
    const keys = ["tuned", "best", "start"].filter((k) => choices[k]);
    const last = opts.deployed && opts.deployed.choice;
    let picked = keys.includes(last) ? last : keys[0]; // what the knee was given, else tuned
    const review = h("div", { id: "deploy-review" });
    const showReview = () => review.replaceChildren(valuesTable(choices[picked].params, opts.knee_params));
    const radios = keys.map((k) => h("label", { class: "check" },
      h("input", { type: "radio", name: "deploy-choice", value: k, id: `deploy-${k}`, checked: k === picked,
        onchange: () => { picked = k; showReview(); } }),
      ` ${choices[k].label}` + (k === "best" && choices[k].update_index ? ` (update ${choices[k].update_index})` : "")));
    const status = h("p", { class: "small", id: "deploy-status" },
      opts.deployed ? opts.deployed.message : "The knee keeps walking on the tuned set until you choose.");
    const lasts = h("p", { class: "muted small", id: "deploy-lasts" },
      opts.lasts_text ? `Once put on the knee: ${opts.lasts_text}.` : "");
    const button = h("button", { class: "primary", id: "btn-deploy", onclick: async () => {
      button.disabled = true;
      try {
        await api("POST", `/api/sessions/${sid}/deploy`, { choice: picked, params: choices[picked].params });
        await offer();
      } catch (e) { toast(describe(e)); button.disabled = false; }
    } }, "Put on the knee");
    el.replaceChildren(h("h2", {}, "What should the knee keep?"),
      h("p", { class: "muted small" }, "Review the values (changed from what the knee holds now are marked), then put them on the knee."),
      h("div", { class: "deploy-choices" }, ...radios), review, lasts, button, status);
    showReview();
  }

  async function offer() {
    try {
      opts = await api("GET", `/api/sessions/${sid}/deploy`);
    } catch (e) { toast(describe(e)); return; }
    if (opts.knee_params) onKnee(opts.knee_params);
    el.hidden = !opts.deployable || !Object.keys(opts.choices || {}).length;
    if (!el.hidden) render();
  }
  return { el, offer };
}
