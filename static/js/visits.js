// @ts-check
// The patient's visits (appointments) compared over time: per visit its date, clinician and
// reason, its sessions, the target and the knee set it carries forward, the knee profile of
// its result over the normative band and the knee Gait Variable Score (GVS, Baker et al.
// 2009) against the normative band, plotted over the visits. "Open a new visit" starts an
// appointment: the patient's later sessions of that day join it.
/* global uPlot */
import { api } from "./api.js";
import { h, fmt, when, PHASES } from "./dom.js";

const VISIT_COLORS = ["#1f6fb4", "#e07b00", "#2a9d3a", "#8b4fc4", "#c4161c", "#17212e", "#b86e00"];
const color = (i) => VISIT_COLORS[i % VISIT_COLORS.length];

function plot(el, card, opts, data) {
  requestAnimationFrame(() => {
    const width = () => Math.max(240, Math.floor(el.clientWidth || 500));
    const u = new uPlot({ width: width(), height: 220, legend: { live: false }, ...opts }, data, el);
    // follow the card's width (a phone turned, a window resized) without sideways scroll
    new ResizeObserver(() => { if (Math.abs(u.width - width()) > 2) u.setSize({ width: width(), height: 220 }); })
      .observe(card);
  });
}

function newVisitForm(pid, onDone) {
  const date = h("input", { name: "visit_date", type: "date", value: new Date().toLocaleDateString("en-CA") });
  const clinician = h("input", { name: "clinician", maxlength: 120, placeholder: "you" });
  const reason = h("input", { name: "reason", maxlength: 500, placeholder: "e.g. socket refit, review" });
  const err = h("p", { class: "error", role: "alert" });
  return h("form", { id: "new-visit", onsubmit: async (ev) => {
    ev.preventDefault();
    const body = { reason: reason.value.trim() };
    if (date.value) body.visit_date = date.value;
    if (clinician.value.trim()) body.clinician = clinician.value.trim();
    try { await api("POST", `/api/patients/${pid}/visits`, body); await onDone(); } catch (e) { err.textContent = e.message; }
  } }, h("div", { class: "fields" }, h("label", {}, "Date", date), h("label", {}, "Clinician", clinician),
    h("label", { class: "grow" }, "Reason", reason),
    h("button", { type: "submit", id: "btn-new-visit" }, "Open a new visit")), err,
  h("p", { class: "muted small" }, "Sessions started after this join the new visit."));
}

/** @param {string} pid a patient id */
export async function visitsCard(pid) {
  const [v, norm] = await Promise.all([api("GET", `/api/patients/${pid}/visits`),
    api("GET", "/api/normative/adult_natural")]);
  const card = h("div", { class: "card", id: "visits" }, h("h2", {}, "Visits compared"));
  const refresh = async () => card.replaceWith(await visitsCard(pid));
  const form = newVisitForm(pid, refresh);
  card.dataset.visits = String(v.visits.length);
  if (!v.visits.length) { card.append(h("p", { class: "muted" }, "No visits yet."), form); return card; }
  const walked = v.visits.filter((x) => x.profile_deg);
  const plotEl = h("div", { class: "plot band-legend", id: "visits-plot" });
  const gvsEl = h("div", { class: "plot", id: "visits-gvs" });
  const head = ["Visit", "Clinician · reason", "Sessions", "Outcome", "Updates", "Knee GVS (band)",
    ...PHASES.map((p) => `${p} K · θe · C (knee)`)];
  const rows = v.visits.map((x, i) => h("tr", { dataset: { visitId: x.visit_id } },
    h("td", {}, h("span", { class: "swatch", style: `background:${color(i)}` }), ` ${i + 1}: ${x.visit_date}`),
    h("td", {}, [x.clinician, x.reason].filter(Boolean).join(" · ")),
    h("td", { class: "small" }, x.sessions.map((s) => h("span", { class: `badge state-${s.state}`,
      title: `${when(s.created_at)} · ${s.updates} updates` }, s.state))),
    h("td", {}, x.carried_forward ? "nothing walked: settings carried forward"
      : x.succeeded ? "success" : x.updates ? "not reached" : "not walked"),
    h("td", { class: "updates-needed" }, String(x.updates)),
    h("td", { class: "gvs" }, x.gvs_deg == null ? "–" : `${fmt(x.gvs_deg, 1)} deg (${fmt(x.band_gvs_deg, 1)})`),
    ...PHASES.map((p) => {
      const f = (x.knee_params || {})[p];
      return h("td", { class: "small" }, f ? `${fmt(f.k_nm_per_deg, 2)} · ${fmt(f.theta_e_deg, 1)} · ${fmt(f.c_nms_per_deg, 3)}` : "–");
    })));
  card.append(plotEl, gvsEl, h("div", { class: "scroll-x" }, h("table", { class: "grid compact", id: "visits-table" },
    h("thead", {}, h("tr", {}, head.map((t) => h("th", {}, t)))), h("tbody", {}, rows))),
  h("p", { class: "muted small" }, "Profile: mean knee angle of the last update of each visit. "
    + "Knee GVS: RMS difference from the normative mean at 2 % steps (Baker et al. 2009); the band is "
    + "the GVS of a curve one SD from the mean. (knee): what the knee was left on, as the plant "
    + "reported it. Units: K Nm/deg, θe deg, C Nm s/deg."), form);
  const lo = norm.mean_deg.map((m, i) => m - norm.sd_deg[i]);
  const hi = norm.mean_deg.map((m, i) => m + norm.sd_deg[i]);
  plot(plotEl, card, { scales: { x: { time: false, range: [0, 100] }, y: { range: [-5, 75] } },
    axes: [{ label: "gait cycle (%)" }, { label: "knee flexion (deg)" }],
    series: [{}, { label: "−1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
      { label: "+1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
      { label: "normative", stroke: "#6b7785", dash: [6, 4], width: 1.2 },
      ...walked.map((x) => {
        const i = v.visits.indexOf(x);
        return { label: `visit ${i + 1}`, stroke: color(i), width: 2 };
      })],
    bands: [{ series: [2, 1], fill: "rgba(120,140,160,0.18)" }] },
  [v.pct, lo, hi, norm.mean_deg, ...walked.map((x) => x.profile_deg)]);
  const n = v.visits.map((_, i) => i + 1);
  plot(gvsEl, card, { scales: { x: { time: false, range: [0.5, v.visits.length + 0.5] }, y: { range: (_u, _min, max) => [0, Math.max(5, (max || 0) * 1.2)] } },
    axes: [{ label: "visit", incrs: [1] }, { label: "knee GVS (deg)" }],
    series: [{}, { label: "knee GVS", stroke: "#1f6fb4", width: 2, points: { show: true, size: 7 }, spanGaps: true },
      { label: "normative band", stroke: "#6b7785", dash: [6, 4], width: 1.2, points: { show: false } }] },
  [n, v.visits.map((x) => x.gvs_deg), v.visits.map((x) => x.band_gvs_deg)]);
  return card;
}
