// @ts-check
// The patient's visits compared: final knee profiles overlaid on the normative band, the
// parameters each visit left on the knee (as the plant reported them) and the updates each needed.
/* global uPlot */
import { api } from "./api.js";
import { h, fmt, when, PHASES } from "./dom.js";

const VISIT_COLORS = ["#1f6fb4", "#e07b00", "#2a9d3a", "#8b4fc4", "#c4161c", "#17212e", "#b86e00"];

/** @param {string} pid a patient id */
export async function visitsCard(pid) {
  const [v, norm] = await Promise.all([api("GET", `/api/patients/${pid}/visits`),
    api("GET", "/api/normative/adult_natural")]);
  const card = h("div", { class: "card", id: "visits" }, h("h2", {}, "Visits compared"));
  const visits = v.visits.filter((x) => x.profile_deg);
  if (!v.visits.length) { card.append(h("p", { class: "muted" }, "No visits yet.")); return card; }
  const plotEl = h("div", { class: "plot band-legend", id: "visits-plot" });
  const head = ["Visit", "Mode", "Outcome", "Updates needed",
    ...PHASES.map((p) => `${p} on the knee: K · θe · C`)];
  const rows = v.visits.map((x, i) => h("tr", {},
    h("td", {}, h("span", { class: "swatch", style: `background:${VISIT_COLORS[i % VISIT_COLORS.length]}` }),
      ` ${i + 1}: ${when(x.created_at)}`),
    h("td", {}, x.mode.replace("_", " ")),
    h("td", {}, h("span", { class: `badge state-${x.state}` }, x.state)),
    h("td", { class: "updates-needed" }, x.succeeded ? String(x.updates) : `${x.updates} (not reached)`),
    ...PHASES.map((p) => {
      // what the plant reported the knee was left on (deployed, kept or its safe set)
      const f = ((x.knee && x.knee.knee_params) || x.final_params || {})[p];
      return h("td", { class: "small" }, f ? `${fmt(f.k_nm_per_deg, 2)} · ${fmt(f.theta_e_deg, 1)} · ${fmt(f.c_nms_per_deg, 3)}` : "–");
    })));
  card.append(plotEl, h("div", { class: "scroll-x" }, h("table", { class: "grid compact", id: "visits-table" },
    h("thead", {}, h("tr", {}, head.map((t) => h("th", {}, t)))), h("tbody", {}, rows))),
  h("p", { class: "muted small" }, "Final profile: mean knee angle of the last update of each visit. "
    + "Units: K Nm/deg, θe deg, C Nm s/deg."));
  const lo = norm.mean_deg.map((m, i) => m - norm.sd_deg[i]);
  const hi = norm.mean_deg.map((m, i) => m + norm.sd_deg[i]);
  const data = [v.pct, lo, hi, norm.mean_deg, ...visits.map((x) => x.profile_deg)];
  const series = [{}, { label: "−1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
    { label: "+1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
    { label: "normative", stroke: "#6b7785", dash: [6, 4], width: 1.2 },
    ...visits.map((x) => {
      const i = v.visits.indexOf(x);
      return { label: `visit ${i + 1}`, stroke: VISIT_COLORS[i % VISIT_COLORS.length], width: 2 };
    })];
  requestAnimationFrame(() => {
    const width = () => Math.max(240, Math.floor(plotEl.clientWidth || 500));
    const u = new uPlot({ width: width(), height: 220, scales: { x: { time: false, range: [0, 100] }, y: { range: [-5, 75] } },
      axes: [{ label: "gait cycle (%)" }, { label: "knee flexion (deg)" }], series,
      bands: [{ series: [2, 1], fill: "rgba(120,140,160,0.18)" }], legend: { live: false } }, data, plotEl);
    // follow the card's width (a phone turned, a window resized) without sideways scroll
    new ResizeObserver(() => { if (Math.abs(u.width - width()) > 2) u.setSize({ width: width(), height: 220 }); })
      .observe(card);
  });
  card.dataset.visits = String(v.visits.length);
  return card;
}
