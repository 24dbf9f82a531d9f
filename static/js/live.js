// @ts-check
// Live session view: knee profile, per-phase cards, cost and parameter plots, event log,
// audit log, controls (start, pause, resume, stop, emergency stop, override, approve mode),
// the explained proposal (proposal.js), clinical-terms adjustments (adjust.js) and notes
// (notes.js), the end-state banner (endstate.js) and, behind "Engineering", the tuner's
// internals (cost plot, policy updates, learning/deployed, seed). Keyboard: Alt+S presses the
// EMERGENCY STOP (docs/dev/app.md); it sits in a bar no dialog covers (dom.js ask).
import { api, describe } from "./api.js";
import { h, fmt, when, toast, ask, targetText, paramText, limitText, sameParams, TERMS, PHASES, PHASE_COLORS, PARAM_LABELS } from "./dom.js";
import { endStateBox } from "./endstate.js";
import { kneePlot, costPlot, paramPlot, drawsOf } from "./plots.js";
import { overrideEditor } from "./override.js";
import { safetyPanel } from "./safety.js";
import { proposalPanel } from "./proposal.js";
import { adjustPanel } from "./adjust.js";
import { notesPanel } from "./notes.js";
import { targetPanel } from "./target.js";
import { deployPanel } from "./deploy.js";

export const ESTOP_SHORTCUT = { key: "s", altKey: true, label: "Alt+S" };

const TERMINAL = new Set(["succeeded", "stopped", "failed", "estopped"]);
const ENABLED = {
  start: (s) => s === "created",
  pause: (s) => s === "running",
  resume: (s) => s === "paused" || s === "interrupted",
  stop: (s) => !TERMINAL.has(s) && s !== "created",
};

// The tuner's status of a phase in clinical words (the raw one is under "Engineering").
const CLINICAL_STATUS = { learning: "tuning", deployed: "tuning", success: "in target",
  reset: "safety reset", fixed: "not tuned" };

function phaseCard(phase, bounds, kind) {
  const el = h("div", { class: "phase-card", id: `card-${phase}`,
    style: `border-top-color:${PHASE_COLORS[phase]}` });
  const value = (par, name, unit) => {
    const flag = limitText(par[name], bounds[name]);
    return h("dd", { class: flag ? "at-limit" : "", dataset: { param: name },
      title: flag ? `${flag} of its range [${bounds[name].join(", ")}]` : "" },
    typeof par[name] === "number" ? paramText(name, par[name]) : "–", h("small", {}, ` ${unit}`),
    flag ? h("div", { class: "limit-flag" }, flag) : null);
  };
  const render = (p) => {
    p = p || {};
    const par = p.params || {};
    const status = CLINICAL_STATUS[p.status] || p.status;
    el.replaceChildren(
      h("div", { class: "phase-head" }, h("b", {}, phase, h("span", { class: "phase-name" }, ` ${TERMS.phase_names[phase] || ""}`)),
        h("span", { class: `badge status-${p.status || "none"}`, title: TERMS.status_text[p.status] || "" }, status || "waiting")),
      h("div", { class: `target-text ${p.in_target ? "in" : p.status ? "out" : ""}` },
        p.status ? targetText(phase, p.peak_error_deg, p.time_error_pct) : "no update yet"),
      h("dl", {},
        h("dt", {}, "K"), value(par, "k_nm_per_deg", "Nm/deg"),
        h("dt", {}, "θe"), value(par, "theta_e_deg", "deg"),
        h("dt", {}, "C"), value(par, "c_nms_per_deg", "Nm s/deg"),
        h("dt", {}, "peak err"), h("dd", {}, fmt(p.peak_error_deg, 2), h("small", {}, " deg")),
        h("dt", {}, "time err"), h("dd", {}, fmt(p.time_error_pct, 2), h("small", {}, " %")),
        h("dt", { title: kind.in_target_title || "" }, kind.in_target_label || "in target"),
        h("dd", { class: "count" }, `${p.in_target_count ?? 0}/${p.window ?? 10}`)));
  };
  render(null);
  return { el, render };
}

/** @param {HTMLElement} root @param {string} sid */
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
  let state = session.state;
  const act = async (name) => {
    try {
      const s = await api("POST", `/api/sessions/${sid}/${name}`);
      // The stream carries state changes in order; a reply to start/resume can predate the
      // engine's own "running" status, so only an ended session is taken from the reply.
      if (TERMINAL.has(s.state)) setState(s.state, s.reason);
    } catch (e) { toast(describe(e)); }
  };
  for (const name of ["start", "pause", "resume"]) {
    buttons[name] = h("button", { id: `btn-${name}`, onclick: () => act(name) },
      name[0].toUpperCase() + name.slice(1));
  }
  const safety = safetyPanel(sid, session, { onStatus: (s) => {
    setState(s.state, s.reason);
    if (s.knee_params) showKnee(s.knee_params);
  } });
  const estop = safety.estop;
  // the e-stop bar: on a phone fixed at the bottom with the state, the update and the latch
  // next to the button; data-above-dialogs keeps it above every dialog (dom.js ask)
  const barState = h("span", { class: "badge", id: "bar-state" }, session.state);
  const barUpdate = h("span", { class: "bar-update", id: "bar-update" });
  const estopBar = h("div", { class: "estop-bar", id: "estop-bar", dataset: { aboveDialogs: "" } },
    h("div", { class: "bar-status" }, barState, " ", barUpdate), safety.el);
  // the e-stop's keyboard shortcut (documented in docs/dev/app.md): Alt+S presses it
  estop.title = `${estop.title} (${ESTOP_SHORTCUT.label})`;
  estop.setAttribute("aria-keyshortcuts", ESTOP_SHORTCUT.label);
  estop.append(h("span", { class: "kbd" }, ESTOP_SHORTCUT.label));
  buttons.stop = h("button", { id: "btn-stop", onclick: async () => {
    const ok = await ask("Stop this session?", "Stopping is final: the session cannot be "
      + "resumed afterwards (you can start a new session from its final parameters). "
      + "The knee keeps walking on its current parameters; you then choose what it keeps.",
    [{ value: "stop", label: "Stop for good", cls: "danger" }, { value: null, label: "Keep running" }]);
    if (ok === "stop") act("stop");
  } }, "Stop");
  const onKey = (ev) => {
    if (ev.altKey === ESTOP_SHORTCUT.altKey && ev.key.toLowerCase() === ESTOP_SHORTCUT.key
      && !ev.ctrlKey && !ev.metaKey) {
      ev.preventDefault();
      estop.focus();
      estop.click();
    }
  };
  window.addEventListener("keydown", onKey);
  const proposal = proposalPanel(sid, catalog);
  const approveToggle = h("input", { type: "checkbox", id: "approve-mode",
    checked: session.approve_mode ?? !!spec.approve_mode, onchange: async () => {
      const on = approveToggle.checked;
      const body = { on };
      if (!on && proposal.current) {
        const choice = await ask("A proposal is waiting", "Turning approve mode off applies "
          + "every later proposal at once: watch the patient (the page lists what for). "
          + "What should happen to the one waiting now?",
        [{ value: "approve", label: "Apply it", cls: "primary" }, { value: "reject", label: "Reject it" },
          { value: null, label: "Keep approve mode on" }]);
        if (!choice) { approveToggle.checked = true; renderEnd(); return; }
        body.pending = choice;
      }
      try {
        await api("PUT", `/api/sessions/${sid}/approve-mode`, body);
        if (body.pending) proposal.show(null);
      } catch (e) { approveToggle.checked = !on; toast(describe(e)); }
      renderEnd();
    } });
  const proposedBox = proposal.el;
  const deploy = deployPanel(sid, (knee) => showKnee(knee));

  const kneeEl = h("div", { class: "plot", id: "knee-plot" });
  const costEl = h("div", { class: "plot", id: "cost-plot" });
  const paramEls = catalog.param_names.map((n) => h("div", { class: "plot small-plot", id: `param-${n}` }));
  const kinds = session.state_kinds || {};
  const cards = Object.fromEntries(PHASES.map((p) => [p, phaseCard(p, catalog.bounds[p], kinds[p] || {})]));
  // the tuner's internals per phase, behind the "Engineering" disclosure
  const engCells = Object.fromEntries(PHASES.map((p) => [p, h("tr", { id: `eng-${p}` })]));
  const phaseOpts = (p) => (spec.phases || {})[p] || {};
  const renderEng = (p, u) => {
    const o = phaseOpts(p);
    engCells[p].replaceChildren(h("th", {}, p), h("td", {}, u ? u.status : "–"), h("td", {}, u ? fmt(u.cost, 4) : "–"),
      h("td", {}, String(u ? u.policy_updates ?? 0 : 0)), h("td", {}, o.tune === false ? "not tuned" : (kinds[p] || {}).name || "–"),
      h("td", {}, (o.algorithm || "pice").toUpperCase()), h("td", {}, o.initial_policy || "zero"));
  };
  PHASES.forEach((p) => renderEng(p, null));
  const eventList = h("ol", { class: "log", id: "event-log" });
  const endBox = endStateBox(catalog.bounds);
  // approve mode off: what the clinician watches for, and when to step in
  const watchBox = h("section", { class: "watch", id: "watch-box", hidden: true },
    h("b", {}, "Approve mode is off: each change goes to the knee at once. Watch the patient for "),
    "a knee that gives way or buckles in stance, a toe that catches or a hesitant swing, a hard knock "
    + "when the knee straightens at the end of swing, a change of the walking pattern, pain or fear. ",
    h("b", {}, "Step in: "), "EMERGENCY STOP (Alt+S) at any danger; Pause to rest or talk; "
    + "turn approve mode on to check each change before it reaches the knee.");
  // a tab whose stream is closed shows old data: it says so until the stream is back
  const staleBox = h("div", { class: "banner banner-stale", id: "stale", role: "alert", hidden: true });
  const auditList = h("ol", { class: "log", id: "audit-log", hidden: true });
  const cycleInfo = h("span", { class: "muted small", id: "cycle-info" }, "waiting for the first gait cycle");
  // the virtual twin warm start: its search progress, then its result (docs/dev/app.md)
  const twinInfo = h("div", { class: "muted small", id: "twin-info", hidden: !session.twin });
  function showTwin(t) {
    if (!t) return;
    twinInfo.hidden = false;
    if (t.state === "tuning") {
      twinInfo.textContent = `Virtual twin tuning: ${t.evaluations} of ${t.budget} sets tried` +
        (t.best_score == null ? "" : `, best score ${fmt(t.best_score, 3)} (0 = all phases well inside the target)`) +
        ". Start is possible once it is done.";
    } else if (t.state === "done") {
      twinInfo.textContent = t.accepted
        ? `Virtual twin done: score ${fmt(t.start_score, 2)} → ${fmt(t.score, 2)} in ${t.evaluations} sets; the session starts from its parameters.`
        : `Virtual twin done, its parameters not used: ${t.reason || t.error || "no result"}; the session starts from its initial parameters.`;
    } else twinInfo.textContent = "Virtual twin search was interrupted: press Start to tune it again.";
  }
  showTwin(session.twin);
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
      viewer = h("details", { class: "card", id: "viewer", open: true }, h("summary", {}, "3D walker (shown while each cycle is walked)"),
        h("iframe", { src: v.url, title: "3D walker view", loading: "lazy" }));
    }
  } catch { /* viewer disabled */ }

  const exportLinks = [["export.json", "JSON"], ["export.zip", "CSV zip"], ["export.rrd", ".rrd"]]
    .map(([p, l]) => h("a", { class: "button ghost", href: `/api/sessions/${sid}/${p}`,
      download: "", id: `export-${p.split(".")[1]}` }, l));
  const reportLinks = [
    h("a", { class: "button", id: "report-pdf", href: `/api/sessions/${sid}/report.pdf`, download: "" }, "Report (PDF)"),
    h("a", { class: "button ghost", id: "report-html", href: `/api/sessions/${sid}/report.html`, target: "_blank" }, "Print view"),
  ];
  const notes = notesPanel(sid);
  // a phase whose state kind draws no peak box has no peak or timing target to set
  const target = targetPanel(sid, PHASES.filter((p) => !drawsOf(kinds, p).includes("peak_box")));
  const adjust = adjustPanel(sid, catalog);
  const plant = spec.plant || {};
  const body = plant.body;
  const plantText = plant.kind === "device" ? `device ${plant.address || ""}`
    : `simulated walker '${plant.preset || "default"}'` + (body
      ? ` (${body.body_mass_kg} kg, ${body.height_m} m, ${body.side} side, ${body.cadence_steps_per_min} steps/min)`
      : " (preset body)");
  const started = session.started_at || session.created_at;

  root.replaceChildren(h("section", { class: "live" },
    h("div", { class: "live-head" },
      h("div", { class: "head-id" }, h("a", { class: "back", href: `#/patients/${session.patient_id}` }, "← ", patient ? patient.name : "patient"),
        h("h1", { id: "session-title" }, patient ? patient.name : "Session", h("span", { class: "muted small" },
          ` · ${plantText} · ${new Date(started * 1000).toLocaleString()} · ${(TERMS.option_text.mode || {})[spec.mode] || spec.mode || session.mode}`),
        " ", stateBadge), progress, " ", reason),
      h("div", { class: "controls" }, buttons.start, buttons.pause, buttons.resume, buttons.stop,
        h("label", { class: "check", title: "each proposed change waits for your approval" }, approveToggle, "Approve mode"),
        h("span", { class: "exports" }, ...reportLinks, h("span", { class: "muted small" }, "Export:"), ...exportLinks)),
      estopBar),
    staleBox, endBox.el, safety.banners, safety.releaseBox, deploy.el, twinInfo, watchBox,
    proposedBox,
    h("div", { class: "live-grid" },
      h("div", { class: "card area-knee" }, h("div", { class: "card-head" }, h("h2", {}, "Knee profile"), cycleInfo), kneeEl),
      h("div", { class: "phase-cards area-cards" }, PHASES.map((p) => cards[p].el)),
      h("details", { class: "card area-cost eng", id: "engineering", ontoggle: () => cost.resize() },
        h("summary", {}, "Engineering ", h("span", { class: "muted small" }, "(the tuner's internals)")),
        h("p", { class: "muted small" }, `Seed ${spec.seed ?? 0} · at most ${spec.max_updates || catalog.max_updates_default} updates`),
        h("div", { class: "scroll-x" }, h("table", { class: "grid compact", id: "engineering-table" },
          h("thead", {}, h("tr", {}, ...["Phase", "Tuner status", "Stage cost", "Policy updates", "State kind",
            "Algorithm", "Initial policy"].map((t) => h("th", {}, t)))), h("tbody", {}, PHASES.map((p) => engCells[p])))),
        h("h3", {}, "Stage cost per phase ",
          h("span", { class: "muted small" }, "▼ marks a policy update; lower is closer to target")), costEl),
      h("div", { class: "card area-params" }, h("h2", {}, "Parameter evolution"),
        h("div", { class: "param-plots" }, paramEls)),
      h("div", { class: "area-side" },
        h("div", { class: "card log-card" }, h("div", { class: "tabs" }, tabEvents, tabAudit,
          h("label", { class: "check small tuner-toggle", title: "policy updates and learning paused / resumed" },
            h("input", { type: "checkbox", id: "show-tuner-events",
              onchange: (ev) => eventList.classList.toggle("show-tuner", ev.target.checked) }), "tuner events")),
          eventList, auditList),
        viewer, target.el, adjust.el, override, notes.el))));

  const knee = kneePlot(kneeEl, normative, kinds);
  target.bind(knee);
  const cost = costPlot(costEl);
  const params = catalog.param_names.map((n, i) => paramPlot(paramEls[i], n, PARAM_LABELS[n]));
  const maxUpdates = spec.max_updates || catalog.max_updates_default;

  let updateIndex = session.update_index || 0;
  const lastPhase = {}; // the last update's result per phase
  let tuned = session.params || null; // the parameters the tuner last applied
  let kneeHeld = session.knee_params || null; // what the plant reports it holds
  const safeSet = (session.safety || {}).release_params || catalog.start_params;
  function renderEnd() {
    endBox.render({ state, updateIndex, phases: lastPhase, tuned,
      knee: TERMINAL.has(state) ? kneeHeld : null, safeSet, latched: safety.latched, patientId: session.patient_id });
    watchBox.hidden = approveToggle.checked || TERMINAL.has(state) || state === "created";
  }
  function setState(st, why) {
    if ((st === "succeeded" || st === "stopped") && st !== state) deploy.offer();
    state = st;
    for (const badge of [stateBadge, barState]) {
      badge.textContent = state;
      badge.className = `badge state-${state}`;
    }
    reason.textContent = why ? `(${why})` : "";
    for (const [name, ok] of Object.entries(ENABLED)) buttons[name].disabled = !ok(state);
    estop.disabled = false; // the emergency stop is never disabled
    renderEnd();
  }
  function setProgress(i) {
    updateIndex = i;
    progress.textContent = `update ${i} / ${maxUpdates}`;
    barUpdate.textContent = `update ${i}/${maxUpdates}`;
  }
  setState(session.state, session.reason);
  setProgress(session.update_index || 0);

  function onApproval(msg) {
    approveToggle.checked = !!msg.approve_mode;
    renderEnd();
    proposal.show(msg.proposal || null);
  }
  proposal.show(session.proposal || null);
  function onUpdate(u) {
    cost.add(u);
    params.forEach((p) => p.add(u));
    if (kneeShown) return; // stopped: the cards keep what is in force at the knee
    for (const p of PHASES) {
      lastPhase[p] = u.phases[p] || lastPhase[p] || null;
      cards[p].render(u.phases[p] ? { ...u.phases[p], params: (u.params || {})[p] || u.phases[p].params } : null);
      if (u.phases[p]) renderEng(p, u.phases[p]);
    }
    if (u.params) tuned = u.params;
    setProgress(u.update_index);
    if (u.params) editor.setLive(u.params);
    renderEnd();
  }
  // After any stop the cards show what the plant reports it holds (the safe set, or the set
  // it keeps walking on), named as such.
  let kneeShown = false;
  function showKnee(knee) {
    kneeShown = true;
    kneeHeld = knee;
    const onSafe = sameParams(knee, safeSet);
    for (const p of PHASES) {
      if (knee[p]) cards[p].render({ ...(lastPhase[p] || {}), params: knee[p], status: onSafe ? "at knee (safe set)" : "at knee" });
    }
    editor.setLive(knee);
    proposedBox.hidden = true;
    root.dataset.knee = "shown";
    renderEnd();
  }
  const seenEvents = new Set();
  function onEvent(e) {
    const key = `${e.kind}|${e.phase}|${e.update_index}|${e.message}`;
    if (seenEvents.has(key)) return; // stored events and the bus replay overlap
    seenEvents.add(key);
    safety.onEvent(e);
    if (e.kind === "out_of_reach" || e.kind === "target_changed") target.refresh();
    if (e.kind === "estop_released") renderEnd();
    const li = h("li", { class: `ev-${e.kind}`, title: `${e.kind}: ${e.message}` },
      h("time", {}, new Date((e.t_wall_s || e.created_at || Date.now() / 1000) * 1000).toLocaleTimeString()),
      " ", e.text || e.message,
      (e.text || "").includes(`by ${e.actor}`) ? null : h("span", { class: "muted small" }, ` · ${e.actor}`));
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
    if (session.state === "succeeded" || session.state === "stopped") deploy.offer();
  } catch (e) { toast(describe(e)); }

  let lastSeq = 0;
  let lastStream = null; // a new stream_id (server restart) restarts seq at 1
  let ws = null;
  let closed = false;
  const decoder = new TextDecoder();
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${proto}://${location.host}/api/sessions/${sid}/stream`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { staleBox.hidden = true; root.dataset.stream = "open"; };
    ws.onmessage = (ev) => {
      const msg = JSON.parse(typeof ev.data === "string" ? ev.data : decoder.decode(ev.data));
      if (msg.stream_id !== lastStream) { lastStream = msg.stream_id; lastSeq = 0; }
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
      } else if (msg.type === "safety") { safety.update(msg); renderEnd(); }
      else if (msg.type === "event") onEvent(msg);
      else if (msg.type === "approval") onApproval(msg);
      else if (msg.type === "note") notes.refresh();
      else if (msg.type === "target") target.refresh();
      else if (msg.type === "twin") showTwin(msg);
    };
    ws.onclose = (ev) => {
      if (!closed && ev.code === 4401) window.dispatchEvent(new CustomEvent("kneetune:unauthenticated"));
      root.dataset.stream = "closed";
      if (closed || [4401, 4403, 4404].includes(ev.code)) return;
      if (staleBox.hidden) {
        staleBox.replaceChildren(h("b", {}, "Not live: "), `the connection to the server closed at `
          + `${new Date().toLocaleTimeString()}. What this tab shows may be out of date; it reconnects by itself. `,
        h("button", { class: "small-btn", onclick: () => location.reload() }, "Reload"));
        staleBox.hidden = false;
      }
      setTimeout(() => { if (!closed) connect(); }, 1000);
    };
  }
  connect();
  notes.refresh();
  target.refresh();
  const onResize = () => { knee.resize(); cost.resize(); params.forEach((p) => p.resize()); };
  window.addEventListener("resize", onResize);
  return () => {
    closed = true;
    if (ws) ws.close();
    window.removeEventListener("resize", onResize);
    window.removeEventListener("keydown", onKey);
  };
}
