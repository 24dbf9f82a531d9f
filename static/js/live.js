// Live session view: knee profile, per-phase cards, cost and parameter plots, event log,
// audit log, controls (start, pause, resume, stop, emergency stop, override, approve mode).
import { api, describe } from "./api.js";
import { h, fmt, when, toast, PHASES, PHASE_COLORS, PARAM_LABELS } from "./dom.js";
import { kneePlot, costPlot, paramPlot } from "./plots.js";
import { overrideEditor } from "./override.js";
import { safetyPanel } from "./safety.js";

const TERMINAL = new Set(["succeeded", "stopped", "failed", "estopped"]);
const ENABLED = {
  start: (s) => s === "created",
  pause: (s) => s === "running",
  resume: (s) => s === "paused" || s === "interrupted",
  stop: (s) => !TERMINAL.has(s) && s !== "created",
};

function phaseCard(phase) {
  const el = h("div", { class: "phase-card", id: `card-${phase}`,
    style: `border-top-color:${PHASE_COLORS[phase]}` });
  const render = (p) => {
    p = p || {};
    const par = p.params || {};
    el.replaceChildren(
      h("div", { class: "phase-head" }, h("b", {}, phase),
        h("span", { class: `badge status-${p.status || "none"}` }, p.status || "waiting")),
      h("dl", {},
        h("dt", {}, "K"), h("dd", {}, fmt(par.k_nm_per_deg, 3), h("small", {}, " Nm/deg")),
        h("dt", {}, "θe"), h("dd", {}, fmt(par.theta_e_deg, 2), h("small", {}, " deg")),
        h("dt", {}, "C"), h("dd", {}, fmt(par.c_nms_per_deg, 4), h("small", {}, " Nm s/deg")),
        h("dt", {}, "peak err"), h("dd", {}, fmt(p.peak_error_deg, 2), h("small", {}, " deg")),
        h("dt", {}, "time err"), h("dd", {}, fmt(p.time_error_pct, 2), h("small", {}, " %")),
        h("dt", {}, "in target"),
        h("dd", { class: "count" }, `${p.in_target_count ?? 0}/${p.window ?? 10}`),
        h("dt", {}, "cost"), h("dd", {}, fmt(p.cost, 4)),
        h("dt", {}, "policy upd."), h("dd", {}, String(p.policy_updates ?? 0))));
  };
  render(null);
  return { el, render };
}

export async function liveView(root, sid) {
  const [session, catalog] = await Promise.all([
    api("GET", `/api/sessions/${sid}`), api("GET", "/api/catalog")]);
  const spec = session.spec || {};
  const normative = await api("GET", `/api/normative/${spec.target_curve || "adult_natural"}`);
  let patient = null;
  try { patient = await api("GET", `/api/patients/${session.patient_id}`); } catch { /* shown as id */ }

  const stateBadge = h("span", { class: "badge", id: "state" }, session.state);
  const progress = h("span", { class: "muted", id: "progress" });
  const reason = h("span", { class: "muted small", id: "reason" });
  const buttons = {};
  const act = async (name) => {
    try {
      const s = await api("POST", `/api/sessions/${sid}/${name}`);
      // The stream carries state changes in order; a reply to start/resume can predate the
      // engine's own "running" status, so only an ended session is taken from the reply.
      if (TERMINAL.has(s.state)) setState(s.state, s.reason);
    } catch (e) { toast(describe(e)); }
  };
  for (const name of ["start", "pause", "resume", "stop"]) {
    buttons[name] = h("button", { id: `btn-${name}`, onclick: () => act(name) },
      name[0].toUpperCase() + name.slice(1));
  }
  const safety = safetyPanel(sid, session, { onStatus: (s) => {
    setState(s.state, s.reason);
    if (s.knee_params) showKnee(s.knee_params);
  } });
  const estop = safety.estop;
  const approveToggle = h("input", { type: "checkbox", id: "approve-mode",
    checked: !!spec.approve_mode, onchange: async () => {
      try { await api("PUT", `/api/sessions/${sid}/approve-mode`, { on: approveToggle.checked }); }
      catch (e) { approveToggle.checked = !approveToggle.checked; toast(describe(e)); }
    } });
  const proposedBox = h("div", { class: "proposed", id: "proposed", hidden: true });

  const kneeEl = h("div", { class: "plot", id: "knee-plot" });
  const costEl = h("div", { class: "plot", id: "cost-plot" });
  const paramEls = catalog.param_names.map((n) => h("div", { class: "plot small-plot", id: `param-${n}` }));
  const cards = Object.fromEntries(PHASES.map((p) => [p, phaseCard(p)]));
  const eventList = h("ol", { class: "log", id: "event-log" });
  const auditList = h("ol", { class: "log", id: "audit-log", hidden: true });
  const cycleInfo = h("span", { class: "muted small", id: "cycle-info" }, "waiting for the first gait cycle");
  // an override while a proposal waits replaces it at once (the engine drops the proposal)
  const editor = overrideEditor(sid, catalog, session.knee_params || spec.initial_params, {
    onApplied: () => { proposedBox.hidden = true; } });
  const override = editor.el;
  const tabEvents = h("button", { class: "tab active", onclick: () => showTab("events") }, "Events");
  const tabAudit = h("button", { class: "tab", onclick: () => showTab("audit") }, "Audit");
  async function showTab(which) {
    tabEvents.classList.toggle("active", which === "events");
    tabAudit.classList.toggle("active", which === "audit");
    eventList.hidden = which !== "events";
    auditList.hidden = which !== "audit";
    if (which === "audit") {
      try {
        const rows = await api("GET", `/api/sessions/${sid}/audit`);
        auditList.replaceChildren(...rows.reverse().map((a) => h("li", {},
          h("time", {}, when(a.ts)), h("b", {}, ` ${a.actor} `), a.action,
          h("span", { class: "muted small" }, ` ${JSON.stringify(a.details || {})}`))));
      } catch (e) { toast(describe(e)); }
    }
  }

  let viewer = null;
  try {
    const v = await api("GET", `/api/sessions/${sid}/viewer`);
    if (v.url) {
      viewer = h("details", { class: "card", id: "viewer", open: true }, h("summary", {}, "3D walker (one update behind)"),
        h("iframe", { src: v.url, title: "3D walker view", loading: "lazy" }));
    }
  } catch { /* viewer disabled */ }

  const exportLinks = [["export.json", "JSON"], ["export.zip", "CSV zip"], ["export.rrd", ".rrd"]]
    .map(([p, l]) => h("a", { class: "button ghost", href: `/api/sessions/${sid}/${p}`,
      download: "", id: `export-${p.split(".")[1]}` }, l));

  root.replaceChildren(h("section", { class: "live" },
    h("div", { class: "live-head" },
      h("div", {}, h("a", { class: "back", href: `#/patients/${session.patient_id}` }, "← ", patient ? patient.name : "patient"),
        h("h1", {}, `Session · ${spec.mode || session.mode || ""}`, " ", stateBadge), progress, " ", reason),
      h("div", { class: "controls" }, buttons.start, buttons.pause, buttons.resume, buttons.stop,
        h("label", { class: "check" }, approveToggle, "Approve mode"),
        h("span", { class: "exports" }, "Export:", ...exportLinks)),
      safety.el),
    safety.banners, safety.releaseBox,
    proposedBox,
    h("div", { class: "live-grid" },
      h("div", { class: "col-main" },
        h("div", { class: "card" }, h("div", { class: "card-head" }, h("h2", {}, "Knee profile"), cycleInfo), kneeEl),
        h("div", { class: "card" }, h("h2", {}, "Stage cost per phase ",
          h("span", { class: "muted small" }, "▼ marks a policy update")), costEl),
        h("div", { class: "card" }, h("h2", {}, "Parameter evolution"),
          h("div", { class: "param-plots" }, paramEls))),
      h("div", { class: "col-side" },
        h("div", { class: "phase-cards" }, PHASES.map((p) => cards[p].el)),
        h("div", { class: "card log-card" }, h("div", { class: "tabs" }, tabEvents, tabAudit),
          eventList, auditList),
        override, viewer))));

  const knee = kneePlot(kneeEl, normative);
  const cost = costPlot(costEl);
  const params = catalog.param_names.map((n, i) => paramPlot(paramEls[i], n, PARAM_LABELS[n]));
  const maxUpdates = spec.max_updates || catalog.max_updates_default;

  function setState(state, why) {
    stateBadge.textContent = state;
    stateBadge.className = `badge state-${state}`;
    reason.textContent = why ? `(${why})` : "";
    for (const [name, ok] of Object.entries(ENABLED)) buttons[name].disabled = !ok(state);
    estop.disabled = false; // the emergency stop is never disabled
  }
  function setProgress(i) { progress.textContent = `update ${i} / ${maxUpdates}`; }
  setState(session.state, session.reason);
  setProgress(session.update_index || 0);

  function showProposed(update) {
    if (!update.proposed) { proposedBox.hidden = true; return; }
    const rows = PHASES.map((p) => h("span", { class: "prop" }, h("b", {}, p), " K ",
      fmt(update.proposed[p].k_nm_per_deg, 3), " θe ", fmt(update.proposed[p].theta_e_deg, 2),
      " C ", fmt(update.proposed[p].c_nms_per_deg, 4)));
    proposedBox.replaceChildren(h("b", {}, `Proposed update ${update.update_index}: `), ...rows,
      h("button", { class: "primary", id: "btn-approve", onclick: () => act("approve").then(() => { proposedBox.hidden = true; }) }, "Approve"),
      h("button", { id: "btn-reject", onclick: () => act("reject").then(() => { proposedBox.hidden = true; }) }, "Reject"));
    proposedBox.hidden = false;
  }
  const lastPhase = {};
  function onUpdate(u) {
    cost.add(u);
    params.forEach((p) => p.add(u));
    if (kneeShown) return; // stopped: the cards keep what is in force at the knee
    for (const p of PHASES) {
      lastPhase[p] = u.phases[p] || lastPhase[p] || null;
      cards[p].render(u.phases[p] ? { ...u.phases[p], params: (u.params || {})[p] || u.phases[p].params } : null);
    }
    setProgress(u.update_index);
    if (u.params) editor.setLive(u.params);
    showProposed(u);
  }
  // After any stop the cards show what is in force at the knee: the plant's safe set.
  let kneeShown = false;
  function showKnee(knee) {
    kneeShown = true;
    for (const p of PHASES) {
      if (knee[p]) cards[p].render({ ...(lastPhase[p] || {}), params: knee[p], status: "at knee (safe set)" });
    }
    editor.setLive(knee);
    proposedBox.hidden = true;
    root.dataset.knee = "shown";
  }
  const seenEvents = new Set();
  function onEvent(e) {
    const key = `${e.kind}|${e.phase}|${e.update_index}|${e.message}`;
    if (seenEvents.has(key)) return; // stored events and the bus replay overlap
    seenEvents.add(key);
    safety.onEvent(e);
    const li = h("li", { class: `ev-${e.kind}` }, h("time", {}, new Date((e.t_wall_s || e.created_at || Date.now() / 1000) * 1000).toLocaleTimeString()),
      h("b", {}, ` ${e.kind}`), e.phase ? ` ${e.phase}` : "", ` · ${e.actor} · `, e.message);
    eventList.prepend(li);
    while (eventList.children.length > 300) eventList.lastChild.remove();
  }

  // Backfill what the bus history may not hold (after a server restart).
  try {
    const [ups, evs] = await Promise.all([api("GET", `/api/sessions/${sid}/updates`),
      api("GET", `/api/sessions/${sid}/events`)]);
    for (const u of ups) onUpdate({ update_index: u.update_index, phases: u.phases || {}, params: u.params, proposed: null });
    for (const e of evs) onEvent(e);
    if (TERMINAL.has(session.state) && session.knee_params) showKnee(session.knee_params);
  } catch (e) { toast(describe(e)); }

  let lastSeq = 0;
  let ws = null;
  let closed = false;
  const decoder = new TextDecoder();
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${proto}://${location.host}/api/sessions/${sid}/stream`);
    ws.binaryType = "arraybuffer";
    ws.onmessage = (ev) => {
      const msg = JSON.parse(typeof ev.data === "string" ? ev.data : decoder.decode(ev.data));
      if (msg.seq <= lastSeq) return;
      lastSeq = msg.seq;
      if (msg.type === "cycle") {
        knee.setCycle(msg);
        cycleInfo.textContent = `cycle ${msg.cycle_index} · update ${msg.update_index} · ${fmt(msg.duration_s, 2)} s` + (msg.flags && msg.flags.length ? ` · ${msg.flags.join(", ")}` : "");
        root.dataset.cycles = String(Number(root.dataset.cycles || 0) + 1);
      } else if (msg.type === "update") { onUpdate(msg); root.dataset.updates = String(Number(root.dataset.updates || 0) + 1); }
      else if (msg.type === "status") {
        setState(msg.state, msg.reason); setProgress(msg.update_index);
        if (msg.knee_params) showKnee(msg.knee_params);
      } else if (msg.type === "safety") safety.update(msg);
      else if (msg.type === "event") onEvent(msg);
    };
    ws.onclose = (ev) => {
      if (closed || [4401, 4403, 4404].includes(ev.code)) return;
      setTimeout(() => { if (!closed) connect(); }, 1000);
    };
  }
  connect();
  const onResize = () => { knee.resize(); cost.resize(); params.forEach((p) => p.resize()); };
  window.addEventListener("resize", onResize);
  return () => {
    closed = true;
    if (ws) ws.close();
    window.removeEventListener("resize", onResize);
  };
}
