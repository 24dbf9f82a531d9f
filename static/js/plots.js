// @ts-check
// uPlot charts of the live view: knee profile over the normative band with target boxes,
// stage cost per phase with policy-update marks, and the evolution of one parameter.
/* global uPlot */
import { PHASES, PHASE_COLORS } from "./dom.js";

const INT_INCRS = [1, 2, 5, 10, 20, 25, 50, 100, 200, 500, 1000];

function size(el, height) {
  return { width: Math.max(240, Math.floor(el.clientWidth || 600)), height };
}

/**
 * What the knee plot draws for a phase: its state kind's draws (GET /api/sessions/{id}
 * state_kinds, tuner.statekind.StateKind.describe), the peak box when the session names none.
 * @param {Record<string, {draws?: string[]}> | undefined} kinds state kind per phase
 * @param {string} phase
 * @returns {string[]}
 */
export function drawsOf(kinds, phase) {
  return ((kinds || {})[phase] || {}).draws || ["peak_box"];
}

// A phase whose state kind draws "band" is tuned against normative.harmonic (the curve whose
// harmonic state is zero and its +/- 1 SD band): with one, the plot draws that band. A phase
// whose kind draws "peak_box" keeps its peak box; the others get none.
/**
 * @param {HTMLElement & {drawnTarget?: object}} el drawnTarget: what was drawn (for tests)
 * @param {Record<string, any>} normative the target curve and band (GET /api/catalog)
 * @param {Record<string, {draws?: string[]}>} [kinds] state kind per phase (drawsOf)
 */
export function kneePlot(el, normative, kinds = {}) {
  const pct = normative.pct;
  const noBox = PHASES.filter((p) => !drawsOf(kinds, p).includes("peak_box"));
  const harm = PHASES.some((p) => drawsOf(kinds, p).includes("band")) && normative.harmonic;
  const mean = harm ? normative.harmonic.target_deg : normative.mean_deg;
  const lo = harm ? normative.harmonic.band_lo_deg : normative.mean_deg.map((m, i) => m - normative.sd_deg[i]);
  const hi = harm ? normative.harmonic.band_hi_deg : normative.mean_deg.map((m, i) => m + normative.sd_deg[i]);
  const empty = pct.map(() => null);
  const data = [pct, lo, hi, mean, empty];
  let targets = normative.targets.filter((t) => !noBox.includes(t.phase));
  const drawBoxes = (u) => {
    const { ctx } = u;
    ctx.save();
    ctx.lineWidth = 1.5 * devicePixelRatio;
    for (const t of targets) {
      const x0 = u.valToPos(t.pct_range[0], "x", true);
      const x1 = u.valToPos(t.pct_range[1], "x", true);
      const y0 = u.valToPos(t.deg_range[1], "y", true);
      const y1 = u.valToPos(t.deg_range[0], "y", true);
      ctx.strokeStyle = PHASE_COLORS[t.phase];
      ctx.fillStyle = PHASE_COLORS[t.phase] + "33";
      ctx.fillRect(x0, y0, x1 - x0, y1 - y0);
      ctx.strokeRect(x0, y0, x1 - x0, y1 - y0);
      ctx.fillStyle = PHASE_COLORS[t.phase];
      ctx.font = `${11 * devicePixelRatio}px system-ui, sans-serif`;
      ctx.fillText(t.phase, x1 + 3 * devicePixelRatio, y0 + 9 * devicePixelRatio);
    }
    ctx.restore();
  };
  const opts = {
    ...size(el, 250),
    scales: { x: { time: false, range: [0, 100] }, y: { range: [-5, 75] } },
    axes: [{ label: "gait cycle (%)" }, { label: "knee flexion (deg)" }],
    series: [
      {},
      { label: "−1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
      { label: "+1 SD", stroke: "#9aa5b1", width: 0, points: { show: false } },
      { label: harm
          ? `harmonic target: normative mean, RMS within ± 1 SD per phase (${normative.name})${targets.length ? "; peak boxes" : ""}`
          : `normative mean ± 1 SD (${normative.name}), target boxes`,
        stroke: "#6b7785", dash: [6, 4], width: 1.5 },
      { label: "knee (latest cycle)", stroke: "#111827", width: 2.5, spanGaps: false },
    ],
    bands: [{ series: [2, 1], fill: "rgba(120,140,160,0.18)" }],
    hooks: { draw: [drawBoxes] },
    legend: { live: false },
  };
  const u = new uPlot(opts, data, el);
  el.drawnTarget = { pct, lo, hi, mean, boxes: targets.map((t) => t.phase) }; // read by tests
  return {
    u,
    setCycle(msg) {
      data[4] = msg.knee_angle_deg;
      data[0] = msg.pct.length === pct.length ? pct : msg.pct;
      u.setData(data);
    },
    resize() { u.setSize(size(el, 250)); },
    // the session's target (GET /api/sessions/{id}/target phases): the boxes the tuner uses
    setTargets(boxes) {
      targets = boxes.filter((t) => !noBox.includes(t.phase));
      el.drawnTarget = { ...el.drawnTarget, boxes: targets.map((t) => t.phase), targets };
      u.redraw();
    },
  };
}

/** @param {HTMLElement} el */
export function costPlot(el) {
  // x: update index; one series per phase; policy updates drawn as triangles on the curve.
  const data = [[], ...PHASES.map(() => [])];
  const marks = []; // {phase, x, y}
  const drawMarks = (u) => {
    const { ctx } = u;
    ctx.save();
    for (const m of marks) {
      const x = u.valToPos(m.x, "x", true);
      const y = u.valToPos(Math.max(m.y, 1e-5), "y", true);
      const s = 5 * devicePixelRatio;
      ctx.fillStyle = PHASE_COLORS[m.phase];
      ctx.beginPath();
      ctx.moveTo(x, y - s - 2); ctx.lineTo(x - s, y - 2 * s - 4); ctx.lineTo(x + s, y - 2 * s - 4);
      ctx.closePath();
      ctx.fill();
    }
    ctx.restore();
  };
  const opts = {
    ...size(el, 175),
    scales: { x: { time: false }, y: { distr: 3 } },
    axes: [{ label: "impedance update", incrs: INT_INCRS }, { label: "stage cost", size: 60 }],
    series: [{ label: "update" }, ...PHASES.map((p) => ({
      label: p, stroke: PHASE_COLORS[p], width: 1.8, points: { show: false } }))],
    hooks: { draw: [drawMarks] },
    legend: { live: false },
  };
  const u = new uPlot(opts, data, el);
  const seen = new Set();
  return {
    u,
    add(update) {
      if (seen.has(update.update_index)) return;
      seen.add(update.update_index);
      data[0].push(update.update_index);
      PHASES.forEach((p, i) => {
        const ph = update.phases[p] || {};
        const c = typeof ph.cost === "number" ? Math.max(ph.cost, 1e-5) : null;
        data[i + 1].push(c);
        if (ph.policy_updated && c !== null) marks.push({ phase: p, x: update.update_index, y: c });
      });
      u.setData(data);
    },
    resize() { u.setSize(size(el, 175)); },
  };
}

/**
 * @param {HTMLElement} el
 * @param {string} name a parameter (k_nm_per_deg, theta_e_deg, c_nms_per_deg)
 * @param {string} label
 * @param {Record<string, number[]> | null} [boundsByPhase] [lower, upper] per phase
 */
export function paramPlot(el, name, label, boundsByPhase) {
  const data = [[], ...PHASES.map(() => [])];
  const opts = {
    ...size(el, 135),
    scales: { x: { time: false } },
    axes: [{ incrs: INT_INCRS, size: 30 }, { label, size: 55 }],
    series: [{ label: "update" }, ...PHASES.map((p) => ({
      label: p, stroke: PHASE_COLORS[p], width: 1.6, points: { show: false } }))],
    legend: { show: false },
  };
  const u = new uPlot(opts, data, el);
  const seen = new Set();
  return {
    u,
    add(update) {
      if (seen.has(update.update_index) || !update.params) return;
      seen.add(update.update_index);
      data[0].push(update.update_index);
      PHASES.forEach((p, i) => data[i + 1].push(update.params[p] ? update.params[p][name] : null));
      u.setData(data);
    },
    resize() { u.setSize(size(el, 135)); },
    bounds: boundsByPhase,
  };
}
