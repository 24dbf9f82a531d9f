// @ts-check
// Small DOM helpers: element builder, escaping, number formatting, toasts.

/**
 * An element with attributes (class, dataset, on<event> handlers, booleans) and children.
 * @template {keyof HTMLElementTagNameMap} K
 * @param {K} tag
 * @param {Record<string, any> | null} [attrs]
 * @param {...any} children nodes, text, arrays of them; null, undefined and false are skipped
 * @returns {HTMLElementTagNameMap[K]}
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/**
 * @param {unknown} v a number (anything else is shown as text, missing as a dash)
 * @param {number} [digits] decimals
 * @returns {string}
 */
export function fmt(v, digits = 2) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  if (typeof v !== "number") return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 0.01 || a >= 1e5)) return v.toExponential(1);
  return v.toFixed(digits);
}

/**
 * @param {number | null | undefined} unixS a time in Unix seconds
 * @returns {string}
 */
export function when(unixS) {
  if (!unixS) return "–";
  return new Date(unixS * 1000).toLocaleString();
}

let toastTimer = null;
/**
 * @param {string} message
 * @param {string} [kind] "error" (shown longer) or "ok"
 */
export function toast(message, kind = "error") {
  const el = document.getElementById("toast");
  el.textContent = message;
  el.className = `toast ${kind}`;
  el.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { el.hidden = true; }, kind === "error" ? 9000 : 3500);
}

export const PHASES = ["STF", "STE", "SWF", "SWE"];
export const PHASE_COLORS = { STF: "#1f6fb4", STE: "#e07b00", SWF: "#2a9d3a", SWE: "#8b4fc4" };
export const PARAM_LABELS = {
  k_nm_per_deg: "K (Nm/deg)", theta_e_deg: "θe (deg)", c_nms_per_deg: "C (Nm s/deg)",
};

export function clearToast() {
  const el = document.getElementById("toast");
  clearTimeout(toastTimer);
  el.hidden = true;
  el.textContent = "";
}

// Phase names and plain-language tables; replaced by the server's (GET /api/catalog, app/clinic/wording.py).
export const TERMS = {
  phase_names: { STF: "stance flexion", STE: "stance extension", SWF: "swing flexion", SWE: "swing extension" },
  option_text: {}, status_text: {}, target: { peak_deg: 1.5, duration_pct: 3 },
};
/** @param {Record<string, any>} catalog GET /api/catalog */
export function setTerms(catalog) {
  Object.assign(TERMS, { phase_names: catalog.phase_names, option_text: catalog.option_text,
    status_text: catalog.status_text, target: catalog.target });
}
/** @param {string} code a phase (STF, STE, SWF, SWE) @returns {string} */
export function phaseLabel(code) { return `${code} · ${TERMS.phase_names[code] || ""}`; }

// Display resolution of each parameter (digits after the point): K 0.001 Nm/deg, θe 0.01 deg,
// C 0.0001 Nm s/deg. Every value shown or put in an edit box is rounded to it (docs/dev/app.md).
export const DIGITS = { k_nm_per_deg: 3, theta_e_deg: 2, c_nms_per_deg: 4 };
export function paramText(name, v) { return typeof v === "number" ? v.toFixed(DIGITS[name] ?? 4) : fmt(v); }
// Two parameter sets equal at display resolution (a set shown as "the safe set" is one).
export function sameParams(a, b) {
  if (!a || !b) return false;
  return PHASES.every((ph) => a[ph] && b[ph] && Object.keys(PARAM_LABELS).every(
    (n) => paramText(n, a[ph][n]) === paramText(n, b[ph][n])));
}
export function plainName(code) { return String(code).replace(/_/g, " "); }

// A value at or within NEAR_LIMIT_FRACTION of its range from a bound: "at the upper limit",
// "near the lower limit", or null (flagged in the phase cards, the end banner and the review).
export const NEAR_LIMIT_FRACTION = 0.02;
export function limitText(v, [lo, hi]) {
  if (typeof v !== "number" || !(hi > lo)) return null;
  const tol = 1e-9 * (hi - lo);
  if (v < lo - tol || v > hi + tol) return null; // not the bounds its plant enforced
  if (v >= hi - tol) return "at the upper limit";
  if (v <= lo + tol) return "at the lower limit";
  if (hi - v <= NEAR_LIMIT_FRACTION * (hi - lo)) return "near the upper limit";
  if (v - lo <= NEAR_LIMIT_FRACTION * (hi - lo)) return "near the lower limit";
  return null;
}

// The extremum each phase is judged by: STF and SWF a flexion peak, STE and SWE the point of
// fullest extension (tuner/features.py EXTREMUM_KIND), so a positive error of STE or SWE means
// the knee stays more bent than the target, never "too much flexion" at a flexion peak.
const EXTENSION_PHASES = new Set(["STE", "SWE"]);
export function peakText(phase, peakErrDeg, overDeg) {
  if (EXTENSION_PHASES.has(phase)) {
    return peakErrDeg > 0 ? `does not straighten enough: ${overDeg.toFixed(1)} deg more bent than the target`
      : `straightens too far: ${overDeg.toFixed(1)} deg beyond the target`;
  }
  return `${peakErrDeg > 0 ? "too much" : "too little"} flexion: out by ${overDeg.toFixed(1)} deg`;
}
export function timingText(phase, timeErrPct, lateByPct) {
  const what = EXTENSION_PHASES.has(phase) ? "fullest extension" : "flexion peak";
  return `${what} ${timeErrPct > 0 ? "late" : "early"} by ${lateByPct.toFixed(1)} % of the cycle`;
}

// "in target", or how far out: the plain reading of a phase's errors (app/clinic/wording.py target_text).
/**
 * @param {string} phase STF, STE, SWF or SWE (the words follow its extremum)
 * @param {unknown} peakErrDeg peak error in deg
 * @param {unknown} timeErrPct peak-time error in % of the cycle
 * @returns {string}
 */
export function targetText(phase, peakErrDeg, timeErrPct) {
  if (typeof peakErrDeg !== "number" || typeof timeErrPct !== "number") return "no data yet";
  const parts = [];
  const over = Math.abs(peakErrDeg) - TERMS.target.peak_deg;
  if (over > 0) parts.push(peakText(phase, peakErrDeg, over));
  const late = Math.abs(timeErrPct) - TERMS.target.duration_pct;
  if (late > 0) parts.push(timingText(phase, timeErrPct, late));
  return parts.length ? parts.join("; ") : "in target";
}

// A question with buttons [{value, label, cls}]; resolves to the chosen value (null: Esc, or
// an emergency stop pressed meanwhile). It never covers the EMERGENCY STOP: the dialog is
// non-modal over its own backdrop, the rest of the page is made inert except the element
// marked data-above-dialogs (the e-stop bar) and its ancestors, which stack above the
// backdrop and the dialog (app.css "dialogs"). body: a string or nodes (a review table).
// Focus starts on the safe choice (value null) so Enter never takes the drastic one.
/**
 * @param {string} title
 * @param {string | Node | Node[]} body
 * @param {{value: string | null, label: string, cls?: string}[]} buttons
 * @returns {Promise<string | null>}
 */
export function ask(title, body, buttons) {
  return new Promise((resolve) => {
    const keep = document.querySelector("[data-above-dialogs]");
    const inerted = [];
    const spare = (node) => {
      for (let n = node; n && n.parentElement; n = n.parentElement) {
        for (const sib of n.parentElement.children) {
          if (sib !== n && !sib.inert) { sib.inert = true; inerted.push(sib); }
        }
        if (n.parentElement === document.body) break;
      }
    };
    if (keep) spare(keep);
    else for (const el of /** @type {HTMLElement[]} */ ([...document.body.children])) if (!el.inert) { el.inert = true; inerted.push(el); }
    const backdrop = h("div", { class: "ask-backdrop", id: "ask-backdrop" });
    const dlg = h("dialog", { class: "ask", id: "ask", "aria-modal": "true", "aria-labelledby": "ask-title" });
    let open = true;
    const onKey = (ev) => { if (ev.key === "Escape") { ev.preventDefault(); done(null); } };
    const onStop = () => done(null);
    function done(v) {
      if (!open) return;
      open = false;
      for (const el of inerted) el.inert = false;
      document.body.classList.remove("asking");
      document.removeEventListener("keydown", onKey, true);
      window.removeEventListener("kneetune:estop", onStop);
      dlg.close(); dlg.remove(); backdrop.remove();
      resolve(v);
    }
    const btns = buttons.map((b) => h("button", { class: b.cls || "", dataset: { value: b.value },
      onclick: () => done(b.value) }, b.label));
    dlg.append(h("h2", { id: "ask-title" }, title),
      typeof body === "string" ? h("p", {}, body) : h("div", {}, body),
      h("div", { class: "form-actions" }, btns));
    document.addEventListener("keydown", onKey, true);
    window.addEventListener("kneetune:estop", onStop);
    document.body.classList.add("asking");
    document.body.append(backdrop, dlg);
    dlg.show();
    (btns[buttons.findIndex((b) => b.value === null)] || btns[0]).focus();
  });
}
