// Small DOM helpers: element builder, escaping, number formatting, toasts.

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

export function fmt(v, digits = 2) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  if (typeof v !== "number") return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 0.01 || a >= 1e5)) return v.toExponential(1);
  return v.toFixed(digits);
}

export function when(unixS) {
  if (!unixS) return "–";
  return new Date(unixS * 1000).toLocaleString();
}

let toastTimer = null;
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
