// @ts-check
// Hash router and the simple views: login, patient list, patient page (edit, visits compared,
// history with reports, new session), users. Logging out in one tab logs out every tab; it
// asks first while a session runs. The patient list starts with the sessions running now.
import { api, describe, dropPending } from "./api.js";
import { h, fmt, when, toast, ask, clearToast, setTerms } from "./dom.js";
import { newSessionForm } from "./newsession.js";
import { liveView } from "./live.js";
import { patientFields } from "./patientform.js";
import { visitsCard } from "./visits.js";

const view = document.getElementById("view");
let me = null;
let teardown = null;
const pretrainInfo = new Map(); // patient id -> last pre-training message (survives re-renders)
const authChannel = "BroadcastChannel" in window ? new BroadcastChannel("kneetune-auth") : null;

function mount(...nodes) {
  if (teardown) { teardown(); teardown = null; }
  view.replaceChildren(...nodes);
}

// A view that loads data may finish after the user has moved on (a slow list, a quick
// click): guard() gives a mount that only shows it if no newer route has started since.
let routeSeq = 0;
class Superseded extends Error { constructor() { super("the page changed while it loaded"); } }
function guard() {
  const seq = routeSeq;
  return (...nodes) => {
    if (seq !== routeSeq) throw new Superseded();
    mount(...nodes);
  };
}

async function whoami() {
  try { me = await api("GET", "/api/auth/me"); } catch { me = null; }
  document.getElementById("whoami").textContent = me ? `${me.username} (${me.role})` : "";
  document.getElementById("logout").hidden = !me;
  document.getElementById("nav").hidden = !me;
  document.getElementById("nav-users").hidden = !me || me.role !== "admin";
  return me;
}

let catalogCache = null; // the promise of the catalog: loaded once, however many routes ask
function catalog() {
  if (!catalogCache) {
    const load = api("GET", "/api/catalog").then((c) => { setTerms(c); return c; });
    load.catch(() => { if (catalogCache === load) catalogCache = null; }); // tried again
    catalogCache = load;
  }
  return catalogCache;
}

function loginView(message) {
  routeSeq += 1; // nothing still loading may replace the login
  const user = h("input", { name: "username", autocomplete: "username", required: true });
  const pass = h("input", { name: "password", type: "password", autocomplete: "current-password",
    required: true });
  const err = h("p", { class: "error", hidden: true });
  const form = h("form", { class: "card login", onsubmit: async (ev) => {
    ev.preventDefault();
    err.hidden = true;
    try {
      await api("POST", "/api/auth/login", { username: user.value, password: pass.value });
      await whoami();
      authChannel?.postMessage({ type: "login" });
      location.hash = "#/patients";
      route();
    } catch (e) { err.textContent = describe(e); err.hidden = false; }
  } },
  h("h1", {}, "Sign in"),
  message ? h("p", { class: "muted", id: "login-message" }, message) : null,
  h("label", {}, "Username", user),
  h("label", {}, "Password", pass),
  err,
  h("button", { type: "submit", class: "primary" }, "Sign in"));
  mount(h("div", { class: "center" }, form));
  user.focus();
}

async function patientsView() {
  const seq = routeSeq;
  const show = guard();
  const list = h("tbody");
  const table = h("table", { class: "grid" },
    h("thead", {}, h("tr", {}, ...["Name", "Gait style", "Side", "Mass (kg)", "Height (m)",
      "Cadence (steps/min)", "Created"].map((t) => h("th", {}, t)))), list);
  const cat = await catalog();
  const pf = patientFields(cat);
  const form = h("form", { class: "card row-form", id: "new-patient", onsubmit: async (ev) => {
    ev.preventDefault();
    try {
      const p = await api("POST", "/api/patients", pf.value());
      toast(`Patient ${p.name} created`, "ok");
      form.reset();
      await refresh();
    } catch (e) { toast(describe(e)); }
  } },
  h("h2", {}, "New patient"),
  h("div", { class: "fields" }, ...pf.nodes,
    h("button", { type: "submit", class: "primary" }, "Create patient")));

  async function refresh() {
    const patients = await api("GET", "/api/patients");
    list.replaceChildren(...patients.map((p) => h("tr", {},
      h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.name)),
      h("td", {}, p.preset || "–"), h("td", {}, p.side || "–"),
      h("td", {}, fmt(p.body_mass_kg, 1)), h("td", {}, fmt(p.height_m, 2)),
      h("td", {}, fmt(p.cadence_steps_per_min, 0)), h("td", {}, when(p.created_at)))));
    if (!patients.length) list.append(h("tr", {}, h("td", { colspan: 7, class: "muted" },
      "No patients yet: create one below.")));
  }
  const running = h("section", { class: "card", id: "running-sessions" }, h("h2", {}, "Running sessions"),
    h("p", { class: "muted" }, "loading…"));
  show(h("section", { class: "page" }, h("h1", {}, "Patients"), running,
    h("div", { class: "card scroll-x" }, table), form));
  await refresh();
  async function showRunning() {
    const [live, patients] = await Promise.all([runningSessions(), api("GET", "/api/patients")]);
    const names = new Map(patients.map((p) => [p.id, p.name]));
    running.replaceChildren(h("h2", {}, "Running sessions"), live.length
      ? h("ul", { class: "running-list" }, live.map((s) => h("li", { dataset: { sessionId: s.id } },
        h("a", { href: `#/sessions/${s.id}` }, names.get(s.patient_id) || "patient"),
        " ", h("span", { class: `badge state-${s.state}` }, s.state),
        h("span", { class: "muted small" }, ` update ${s.update_index} · started by ${s.created_by} ${when(s.started_at || s.created_at)}`))))
      : h("p", { class: "muted" }, "No session is running."));
  }
  await showRunning();
  if (seq !== routeSeq) return; // a newer page is shown: its teardown stays
  // kept current while the list is shown (sessions started or ended in other tabs)
  const timer = setInterval(() => showRunning().catch(() => {}), RUNNING_REFRESH_MS);
  teardown = () => clearInterval(timer);
}

// Sessions that are not over (running, paused, or interrupted by a server stop).
const ACTIVE = new Set(["running", "paused", "interrupted"]);
const RUNNING_REFRESH_MS = 5000; // how often the patient list re-reads the running sessions
async function runningSessions() {
  return (await api("GET", "/api/sessions")).filter((s) => ACTIVE.has(s.state));
}

const EXPORTS = [["export.json", "JSON"], ["export.zip", "CSV zip"], ["export.rrd", ".rrd"],
  ["export.c3d.zip", "C3D"]];

function editPatientCard(patient, cat, pid) {
  const pf = patientFields(cat, patient);
  const form = h("form", { id: "edit-patient", onsubmit: async (ev) => {
    ev.preventDefault();
    try {
      const p = await api("PATCH", `/api/patients/${pid}`, pf.value(true));
      toast(`Patient ${p.name} saved`, "ok");
      await patientView(pid);
    } catch (e) { toast(describe(e)); }
  } }, h("div", { class: "fields" }, ...pf.nodes,
    h("button", { type: "submit", class: "primary", id: "btn-save-patient" }, "Save patient")));
  return h("details", { class: "card", id: "patient-edit" }, h("summary", {}, "Edit patient"), form);
}

async function patientView(pid) {
  const show = guard();
  const [patient, sessions, cat] = await Promise.all([
    api("GET", `/api/patients/${pid}`), api("GET", `/api/patients/${pid}/sessions`), catalog()]);
  let form = null;
  const startFrom = async (sid) => {
    try { form.prefill(await api("GET", `/api/sessions/${sid}/start-from`)); } catch (e) { toast(describe(e)); }
  };
  const rows = sessions.slice().reverse().map((s) => h("tr", { dataset: { sessionId: s.id } },
    h("td", {}, when(s.created_at)), h("td", {}, s.mode.replace("_", " ")),
    h("td", {}, h("span", { class: `badge state-${s.state}` }, s.state)),
    h("td", {}, String(s.update_index)), h("td", {}, s.created_by),
    h("td", { class: "actions" },
      h("a", { class: "button", href: `#/sessions/${s.id}` }, "Open"),
      h("button", { class: "start-from", onclick: () => startFrom(s.id),
        title: "fill the new-session form with this session's final parameters" }, "Start from this"),
      h("a", { class: "button ghost report-pdf", href: `/api/sessions/${s.id}/report.pdf`, download: "" }, "Report PDF"),
      h("a", { class: "button ghost", href: `/api/sessions/${s.id}/report.html`, target: "_blank" }, "Print"),
      ...EXPORTS.map(([path, label]) => h("a", { class: "button ghost",
        href: `/api/sessions/${s.id}/${path}`, download: "" }, label)))));
  const history = h("div", { class: "card" }, h("h2", {}, "Session history"),
    sessions.length ? h("div", { class: "scroll-x" }, h("table", { class: "grid", id: "history" },
      h("thead", {}, h("tr", {}, ...["Created", "Mode", "State", "Updates", "By", ""].map(
        (t) => h("th", {}, t)))), h("tbody", {}, rows)))
      : h("p", { class: "muted" }, "No sessions yet."));
  const jobInfo = h("span", { class: "muted small", id: "pretrain-info" }, pretrainInfo.get(pid) || "");
  const say = (text) => { pretrainInfo.set(pid, text); jobInfo.textContent = text; };
  const pretrainBtn = h("button", { id: "btn-pretrain", disabled: !sessions.length, onclick: async () => {
    try {
      let job = await api("POST", "/api/pretrain", { patient_ids: [pid], mode: "level",
        name: `${patient.name} (level)` });
      say(`pre-training ${job.state}…`);
      while (job.state === "queued" || job.state === "running") {
        await new Promise((r) => setTimeout(r, 1000));
        job = await api("GET", `/api/pretrain/${job.id}`);
      }
      say(job.state === "done"
        ? `policy ${job.result.policy_id.slice(0, 8)} ready: pick it as "pretrained" below`
        : `pre-training failed: ${job.error}`);
      if (job.state === "done" && location.hash === `#/patients/${pid}`) await patientView(pid);
    } catch (e) { toast(describe(e)); }
  } }, "Pre-train a policy from these sessions");
  history.append(h("div", { class: "form-actions" }, pretrainBtn, jobInfo));
  form = newSessionForm(patient, cat, async (spec) => {
    const s = await api("POST", "/api/sessions", spec);
    location.hash = `#/sessions/${s.id}`;
  });
  const body = [patient.body_mass_kg && `${patient.body_mass_kg} kg`, patient.height_m && `${patient.height_m} m`,
    patient.side && `${patient.side} side`, patient.cadence_steps_per_min && `${patient.cadence_steps_per_min} steps/min`]
    .filter(Boolean).join(" · ");
  let visits = null;
  try { visits = await visitsCard(pid); } catch (e) { toast(describe(e)); }
  show(h("section", { class: "page" },
    h("p", {}, h("a", { href: "#/patients" }, "← Patients")),
    h("h1", {}, patient.name, h("span", { class: "muted small" },
      `  ${body || "body not recorded"} · gait style ${patient.preset || "default"}`)),
    editPatientCard(patient, cat, pid),
    h("div", { class: "two-col" }, form, h("div", {}, history, visits))));
}

async function usersView() {
  const show = guard();
  const body = h("tbody");
  async function refresh() {
    const users = await api("GET", "/api/users");
    body.replaceChildren(...users.map((u) => {
      const role = h("select", { name: `role-${u.username}`, onchange: async () => {
        try { await api("PATCH", `/api/users/${u.id}`, { role: role.value }); toast("Role changed", "ok"); }
        catch (e) { toast(describe(e)); }
        await refresh();
      } }, ["clinician", "admin"].map((r) => h("option", { value: r, selected: r === u.role }, r)));
      const active = h("input", { type: "checkbox", name: `active-${u.username}`, checked: u.active, onchange: async () => {
        try { await api("PATCH", `/api/users/${u.id}`, { active: active.checked }); }
        catch (e) { toast(describe(e)); }
        await refresh();
      } });
      return h("tr", {}, h("td", {}, u.username), h("td", {}, u.display_name || "–"),
        h("td", {}, role), h("td", {}, active), h("td", {}, when(u.created_at)));
    }));
    if (me && !users.some((u) => u.username === me.username && u.role === "admin")) {
      await whoami();
      route();
    }
  }
  const name = h("input", { name: "username", required: true, maxlength: 64 });
  const display = h("input", { name: "display_name", maxlength: 200 });
  const pw = h("input", { name: "password", type: "password", required: true, minlength: 10 });
  const role = h("select", { name: "role" }, h("option", { value: "clinician" }, "clinician"),
    h("option", { value: "admin" }, "admin"));
  const form = h("form", { class: "card", id: "new-user", onsubmit: async (ev) => {
    ev.preventDefault();
    try {
      await api("POST", "/api/users", { username: name.value, display_name: display.value,
        password: pw.value, role: role.value });
      form.reset();
      toast("User created", "ok");
      await refresh();
    } catch (e) { toast(describe(e)); }
  } }, h("h2", {}, "New user"), h("div", { class: "fields" }, h("label", {}, "Username", name),
    h("label", {}, "Display name", display), h("label", {}, "Password (10+ characters)", pw),
    h("label", {}, "Role", role), h("button", { type: "submit", class: "primary" }, "Create user")));
  show(h("section", { class: "page" }, h("h1", {}, "Users"),
    h("div", { class: "card scroll-x" }, h("table", { class: "grid", id: "users" }, h("thead", {}, h("tr", {},
      ...["Username", "Name", "Role", "Active", "Created"].map((t) => h("th", {}, t)))), body)),
    form));
  await refresh();
}

// Each route loads before it shows; a newer route (a hash change, the login's own redirect)
// supersedes it, also while it waits for the login check or the catalog. The views take their
// guard() at their start, right after the check below, so an older route that loaded last
// never mounts its page over the newer one (the users page replaced by the patient list).
async function route() {
  const seq = ++routeSeq;
  const hash = location.hash || "#/patients";
  if (!me && !(await whoami())) { if (seq === routeSeq) loginView(); return; }
  try {
    await catalog();
    if (seq !== routeSeq) return;
    let m;
    if ((m = hash.match(/^#\/patients\/([\w-]+)$/))) await patientView(m[1]);
    else if (hash === "#/users" && me.role === "admin") await usersView();
    else if ((m = hash.match(/^#\/sessions\/([\w-]+)$/))) {
      const node = h("div", { id: "live-root" });
      mount(node);
      const stop = await liveView(node, m[1]);
      if (seq === routeSeq) teardown = stop;
      else stop(); // the user moved on while it loaded: close its stream at once
    } else await patientsView();
  } catch (e) { if (!(e instanceof Superseded)) toast(describe(e)); }
}

function loggedOut(message) {
  dropPending(); // what the ended login still had in flight is never shown
  catalogCache = null; // a load still in flight never settles now: the next login loads anew
  me = null;
  mount();
  clearToast();
  whoami();
  loginView(message);
}

window.addEventListener("hashchange", route);
window.addEventListener("kneetune:unauthenticated", () => loggedOut("Your login has ended: sign in again."));
authChannel?.addEventListener("message", (ev) => {
  // also after this tab saw its stream closed (4401): the reason is the other tab's logout
  if (ev.data && ev.data.type === "logout") loggedOut("You were logged out in another tab.");
});
document.getElementById("logout").addEventListener("click", async () => {
  let live = [];
  try { live = await runningSessions(); } catch { /* logged out already: nothing to warn of */ }
  if (live.length) {
    const choice = await ask("A session is still running", `${live.length === 1 ? "A tuning session is"
      : `${live.length} tuning sessions are`} still running. Logging out does not stop ${live.length === 1 ? "it" : "them"}: `
      + "the knee keeps walking under the tuner with nobody watching this screen. Stop or pause it first, "
      + "or stay logged in.", [{ value: "logout", label: "Log out anyway", cls: "danger" },
      { value: null, label: "Stay logged in" }]);
    if (choice !== "logout") return;
  }
  if (teardown) { teardown(); teardown = null; } // stop streaming before the token goes
  try { await api("POST", "/api/auth/logout"); } catch { /* already logged out */ }
  authChannel?.postMessage({ type: "logout" });
  loggedOut();
});
route();
