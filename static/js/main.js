// Hash router and the simple views: login, patient list, patient page (history + new session).
import { api, describe } from "./api.js";
import { h, fmt, when, toast } from "./dom.js";
import { newSessionForm } from "./newsession.js";
import { liveView } from "./live.js";

const view = document.getElementById("view");
let me = null;
let teardown = null;

function mount(...nodes) {
  if (teardown) { teardown(); teardown = null; }
  view.replaceChildren(...nodes);
}

async function whoami() {
  try { me = await api("GET", "/api/auth/me"); } catch { me = null; }
  document.getElementById("whoami").textContent = me ? `${me.username} (${me.role})` : "";
  document.getElementById("logout").hidden = !me;
  document.getElementById("nav").hidden = !me;
  document.getElementById("nav-users").hidden = !me || me.role !== "admin";
  return me;
}

function loginView() {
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
      location.hash = "#/patients";
      route();
    } catch (e) { err.textContent = describe(e); err.hidden = false; }
  } },
  h("h1", {}, "Sign in"),
  h("label", {}, "Username", user),
  h("label", {}, "Password", pass),
  err,
  h("button", { type: "submit", class: "primary" }, "Sign in"));
  mount(h("div", { class: "center" }, form));
  user.focus();
}

async function patientsView() {
  const list = h("tbody");
  const table = h("table", { class: "grid" },
    h("thead", {}, h("tr", {}, h("th", {}, "Name"), h("th", {}, "Sim preset"),
      h("th", {}, "Side"), h("th", {}, "Mass (kg)"), h("th", {}, "Height (m)"),
      h("th", {}, "Created"))), list);
  const catalog = await api("GET", "/api/catalog");
  const name = h("input", { name: "name", required: true, maxlength: 120, placeholder: "Name or pseudonym" });
  const preset = h("select", { name: "preset" },
    Object.keys(catalog.presets).map((p) => h("option", { value: p, selected: p === "default" }, p)));
  const side = h("select", { name: "side" }, h("option", { value: "right" }, "right"),
    h("option", { value: "left" }, "left"));
  const mass = h("input", { name: "body_mass_kg", type: "number", min: 20, max: 250, step: "0.1",
    placeholder: "75" });
  const height = h("input", { name: "height_m", type: "number", min: 1.0, max: 2.3, step: "0.01",
    placeholder: "1.75" });
  const notes = h("input", { name: "notes", maxlength: 4000, placeholder: "Notes" });
  const form = h("form", { class: "card row-form", id: "new-patient", onsubmit: async (ev) => {
    ev.preventDefault();
    const body = { name: name.value.trim(), preset: preset.value, side: side.value,
      notes: notes.value };
    if (mass.value) body.body_mass_kg = Number(mass.value);
    if (height.value) body.height_m = Number(height.value);
    try {
      const p = await api("POST", "/api/patients", body);
      toast(`Patient ${p.name} created`, "ok");
      form.reset();
      await refresh();
    } catch (e) { toast(describe(e)); }
  } },
  h("h2", {}, "New patient"),
  h("div", { class: "fields" },
    h("label", {}, "Name", name), h("label", {}, "Sim preset", preset),
    h("label", {}, "Side", side), h("label", {}, "Mass (kg)", mass),
    h("label", {}, "Height (m)", height), h("label", { class: "grow" }, "Notes", notes),
    h("button", { type: "submit", class: "primary" }, "Create patient")));

  async function refresh() {
    const patients = await api("GET", "/api/patients");
    list.replaceChildren(...patients.map((p) => h("tr", {},
      h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.name)),
      h("td", {}, p.preset || "–"), h("td", {}, p.side || "–"),
      h("td", {}, fmt(p.body_mass_kg, 1)), h("td", {}, fmt(p.height_m, 2)),
      h("td", {}, when(p.created_at)))));
    if (!patients.length) list.append(h("tr", {}, h("td", { colspan: 6, class: "muted" },
      "No patients yet: create one below.")));
  }
  mount(h("section", { class: "page" }, h("h1", {}, "Patients"),
    h("div", { class: "card" }, table), form));
  await refresh();
}

const EXPORTS = [["export.json", "JSON"], ["export.zip", "CSV zip"], ["export.rrd", ".rrd"]];

async function patientView(pid) {
  const [patient, sessions, catalog] = await Promise.all([
    api("GET", `/api/patients/${pid}`), api("GET", `/api/patients/${pid}/sessions`),
    api("GET", "/api/catalog")]);
  const rows = sessions.slice().reverse().map((s) => h("tr", {},
    h("td", {}, when(s.created_at)), h("td", {}, s.mode),
    h("td", {}, h("span", { class: `badge state-${s.state}` }, s.state)),
    h("td", {}, String(s.update_index)), h("td", {}, s.created_by),
    h("td", { class: "actions" },
      h("a", { class: "button", href: `#/sessions/${s.id}` }, "Open"),
      ...EXPORTS.map(([path, label]) => h("a", { class: "button ghost",
        href: `/api/sessions/${s.id}/${path}`, download: "" }, label)))));
  const history = h("div", { class: "card" }, h("h2", {}, "Session history"),
    sessions.length ? h("table", { class: "grid", id: "history" },
      h("thead", {}, h("tr", {}, ...["Created", "Mode", "State", "Updates", "By", ""].map(
        (t) => h("th", {}, t)))), h("tbody", {}, rows))
      : h("p", { class: "muted" }, "No sessions yet."));
  const jobInfo = h("span", { class: "muted small", id: "pretrain-info" });
  const pretrainBtn = h("button", { id: "btn-pretrain", disabled: !sessions.length, onclick: async () => {
    try {
      let job = await api("POST", "/api/pretrain", { patient_ids: [pid], mode: "level",
        name: `${patient.name} (level)` });
      jobInfo.textContent = `pre-training ${job.state}…`;
      while (job.state === "queued" || job.state === "running") {
        await new Promise((r) => setTimeout(r, 1000));
        job = await api("GET", `/api/pretrain/${job.id}`);
      }
      jobInfo.textContent = job.state === "done"
        ? `policy ${job.result.policy_id.slice(0, 8)} ready: pick it as "pre-trained" below`
        : `pre-training failed: ${job.error}`;
      if (job.state === "done") patientView(pid);
    } catch (e) { toast(describe(e)); }
  } }, "Pre-train a policy from these sessions");
  history.append(h("div", { class: "form-actions" }, pretrainBtn, jobInfo));
  const form = newSessionForm(patient, catalog, async (spec) => {
    const s = await api("POST", "/api/sessions", spec);
    location.hash = `#/sessions/${s.id}`;
  });
  mount(h("section", { class: "page" },
    h("p", {}, h("a", { href: "#/patients" }, "← Patients")),
    h("h1", {}, patient.name, h("span", { class: "muted small" },
      `  preset ${patient.preset || "default"} · ${patient.side || "side ?"}`)),
    h("div", { class: "two-col" }, form, history)));
}

async function usersView() {
  const body = h("tbody");
  async function refresh() {
    const users = await api("GET", "/api/users");
    body.replaceChildren(...users.map((u) => {
      const role = h("select", { onchange: async () => {
        try { await api("PATCH", `/api/users/${u.id}`, { role: role.value }); toast("Role changed", "ok"); }
        catch (e) { toast(describe(e)); }
      } }, ["clinician", "admin"].map((r) => h("option", { value: r, selected: r === u.role }, r)));
      const active = h("input", { type: "checkbox", checked: u.active, onchange: async () => {
        try { await api("PATCH", `/api/users/${u.id}`, { active: active.checked }); }
        catch (e) { toast(describe(e)); }
      } });
      return h("tr", {}, h("td", {}, u.username), h("td", {}, u.display_name || "–"),
        h("td", {}, role), h("td", {}, active), h("td", {}, when(u.created_at)));
    }));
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
  mount(h("section", { class: "page" }, h("h1", {}, "Users"),
    h("div", { class: "card" }, h("table", { class: "grid" }, h("thead", {}, h("tr", {},
      ...["Username", "Name", "Role", "Active", "Created"].map((t) => h("th", {}, t)))), body)),
    form));
  await refresh();
}

async function route() {
  const hash = location.hash || "#/patients";
  if (!me && !(await whoami())) { loginView(); return; }
  try {
    let m;
    if ((m = hash.match(/^#\/patients\/([\w-]+)$/))) await patientView(m[1]);
    else if (hash === "#/users" && me.role === "admin") await usersView();
    else if ((m = hash.match(/^#\/sessions\/([\w-]+)$/))) {
      const node = h("div", { id: "live-root" });
      mount(node);
      teardown = await liveView(node, m[1]);
    } else await patientsView();
  } catch (e) { toast(describe(e)); }
}

window.addEventListener("hashchange", route);
window.addEventListener("kneetune:unauthenticated", () => { me = null; whoami(); loginView(); });
document.getElementById("logout").addEventListener("click", async () => {
  try { await api("POST", "/api/auth/logout"); } catch { /* already logged out */ }
  me = null;
  await whoami();
  loginView();
});
route();
