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

// Phase names and plain-language tables; replaced by the server's (GET /api/catalog, app/plain.py).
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

// "in target", or how far out: the plain reading of a phase's errors (app/plain.py target_text).
/**
 * @param {unknown} peakErrDeg peak error in deg
 * @param {unknown} timeErrPct peak-time error in % of the cycle
 * @returns {string}
 */
export function targetText(peakErrDeg, timeErrPct) {
  if (typeof peakErrDeg !== "number" || typeof timeErrPct !== "number") return "no data yet";
  const parts = [];
  const over = Math.abs(peakErrDeg) - TERMS.target.peak_deg;
  if (over > 0) parts.push(`${peakErrDeg > 0 ? "too much" : "too little"} flexion: out by ${over.toFixed(1)} deg`);
  const late = Math.abs(timeErrPct) - TERMS.target.duration_pct;
  if (late > 0) parts.push(`peak ${timeErrPct > 0 ? "late" : "early"} by ${late.toFixed(1)} % of the cycle`);
  return parts.length ? parts.join("; ") : "in target";
}

// A modal question with buttons [{value, label, cls}]; resolves to the chosen value (null: Esc).
/**
 * @param {string} title
 * @param {string} text
 * @param {{value: string, label: string, cls?: string}[]} buttons
 * @returns {Promise<string | null>}
 */
export function ask(title, text, buttons) {
  return new Promise((resolve) => {
    const dlg = h("dialog", { class: "ask", id: "ask" });
    const done = (v) => { dlg.close(); dlg.remove(); resolve(v); };
    dlg.append(h("h2", {}, title), h("p", {}, text), h("div", { class: "form-actions" },
      buttons.map((b) => h("button", { class: b.cls || "", dataset: { value: b.value },
        onclick: () => done(b.value) }, b.label))));
    dlg.addEventListener("cancel", (ev) => { ev.preventDefault(); ev.stopPropagation(); done(null); });
    document.body.append(dlg);
    dlg.showModal();
  });
}
