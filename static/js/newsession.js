// New-session form: plant, mode, target curve, initial parameters (bounds shown), per-phase
// options and initial policy. Produces an app.specs.SessionSpec body.
import { api, describe } from "./api.js";
import { h, toast, PHASES, PARAM_LABELS } from "./dom.js";
import { readNumber } from "./fields.js";

export function newSessionForm(patient, catalog, onCreate) {
  const plantKind = h("select", { name: "plant_kind" },
    h("option", { value: "sim" }, "Simulated walker"), h("option", { value: "device" }, "Device"));
  const preset = h("select", { name: "preset" }, Object.keys(catalog.presets).map((p) =>
    h("option", { value: p, selected: p === (patient.preset || "default") }, p)));
  const pace = h("select", { name: "pace" },
    h("option", { value: "1" }, "real time"), h("option", { value: "2" }, "2× real time"),
    h("option", { value: "4" }, "4× real time"), h("option", { value: "0" }, "as fast as possible"));
  const address = h("input", { name: "address", value: "ws://127.0.0.1:8765" });
  const pairing = h("input", { name: "pairing_key", placeholder: "pairing key" });
  const simFields = h("div", { class: "fields" }, h("label", {}, "Preset", preset),
    h("label", {}, "Pace", pace));
  const devFields = h("div", { class: "fields", hidden: true },
    h("label", { class: "grow" }, "Device address", address), h("label", {}, "Pairing key", pairing));
  plantKind.addEventListener("change", () => {
    simFields.hidden = plantKind.value !== "sim";
    devFields.hidden = plantKind.value !== "device";
  });
  const mode = h("select", { name: "mode" }, catalog.modes.map((m) => h("option", { value: m }, m)));
  const curve = h("select", { name: "target_curve" }, catalog.curves.map((c) =>
    h("option", { value: c, selected: c === "adult_natural" }, c)));
  const maxUpdates = h("input", { name: "max_updates", type: "number", min: 1, max: 10000,
    value: catalog.max_updates_default });
  const seed = h("input", { name: "seed", type: "number", min: 0, value: 0 });
  const approve = h("input", { name: "approve_mode", type: "checkbox" });

  // Initial parameters with their bounds.
  const inputs = {};
  const paramRows = PHASES.map((ph) => h("tr", {}, h("th", {}, ph),
    ...catalog.param_names.map((n) => {
      const [lo, hi] = catalog.bounds[ph][n];
      const inp = h("input", { type: "text", inputmode: "decimal", title: `allowed [${lo}, ${hi}]`,
        value: String(catalog.start_params[ph][n]), name: `${ph}.${n}`, class: "num", autocomplete: "off" });
      inputs[`${ph}.${n}`] = inp;
      return h("td", {}, inp, h("div", { class: "bounds" }, `[${lo}, ${hi}]`));
    })));
  const paramTable = h("table", { class: "grid compact" }, h("thead", {}, h("tr", {},
    h("th", {}, "Phase"), ...catalog.param_names.map((n) => h("th", {}, PARAM_LABELS[n])))),
  h("tbody", {}, paramRows));

  // Per-phase options.
  const policySelects = [];
  const opts = {};
  const optRows = PHASES.map((ph) => {
    const tune = h("input", { type: "checkbox", checked: true, name: `${ph}.tune` });
    const features = h("select", { name: `${ph}.features` },
      catalog.features.map((f) => h("option", { value: f }, f)));
    const algorithm = h("select", { name: `${ph}.algorithm` },
      catalog.algorithms.map((a) => h("option", { value: a }, a.toUpperCase())));
    const init = h("select", { name: `${ph}.initial_policy` },
      catalog.initial_policies.map((p) => h("option", { value: p }, p)));
    const policy = h("select", { name: `${ph}.policy_id`, disabled: true },
      h("option", { value: "" }, "–"));
    init.addEventListener("change", () => { policy.disabled = init.value !== "pretrained"; });
    policySelects.push(policy);
    opts[ph] = { tune, features, algorithm, init, policy };
    return h("tr", {}, h("th", {}, ph), h("td", {}, tune), h("td", {}, features),
      h("td", {}, algorithm), h("td", {}, init), h("td", {}, policy));
  });
  const optTable = h("table", { class: "grid compact" }, h("thead", {}, h("tr", {},
    ...["Phase", "Tune", "Features", "Algorithm", "Initial policy", "Pre-trained policy"].map(
      (t) => h("th", {}, t)))), h("tbody", {}, optRows));
  api("GET", "/api/policies").then((list) => {
    for (const sel of policySelects) {
      for (const p of list) sel.append(h("option", { value: p.id }, p.label || p.id.slice(0, 8)));
    }
  }).catch(() => {});

  const err = h("p", { class: "error", hidden: true });
  const form = h("form", { class: "card", id: "new-session", onsubmit: async (ev) => {
    ev.preventDefault();
    err.hidden = true;
    // exact values: an empty or non-numeric field is an error on that field, never 0
    const bad = [];
    const initial = {};
    for (const ph of PHASES) {
      initial[ph] = {};
      for (const n of catalog.param_names) {
        const [lo, hi] = catalog.bounds[ph][n];
        const r = readNumber(inputs[`${ph}.${n}`], { min: lo, max: hi });
        if (r.ok) initial[ph][n] = r.value; else bad.push(`${ph} ${PARAM_LABELS[n]}: ${r.error}`);
      }
    }
    const maxU = readNumber(maxUpdates, { min: 1, max: 10000, integer: true });
    if (!maxU.ok) bad.push(`Max updates: ${maxU.error}`);
    const seedV = readNumber(seed, { min: 0, integer: true });
    if (!seedV.ok) bad.push(`Seed: ${seedV.error}`);
    if (bad.length) {
      err.textContent = `Not created: ${bad.join("; ")}`;
      err.hidden = false;
      return;
    }
    const phases = {};
    for (const ph of PHASES) {
      const o = opts[ph];
      phases[ph] = { tune: o.tune.checked, features: o.features.value,
        algorithm: o.algorithm.value, initial_policy: o.init.value,
        policy_id: o.init.value === "pretrained" ? (o.policy.value || null) : null };
    }
    const plant = plantKind.value === "sim"
      ? { kind: "sim", preset: preset.value, pace: Number(pace.value) || null }
      : { kind: "device", address: address.value, pairing_key: pairing.value };
    const spec = { patient_id: patient.id, plant, mode: mode.value, target_curve: curve.value,
      initial_params: initial, phases, max_updates: maxU.value,
      approve_mode: approve.checked, seed: seedV.value };
    try { await onCreate(spec); } catch (e) {
      err.textContent = describe(e); err.hidden = false; toast(describe(e));
    }
  } },
  h("h2", {}, "New tuning session"),
  h("div", { class: "fields" }, h("label", {}, "Plant", plantKind), h("label", {}, "Mode", mode),
    h("label", {}, "Target curve", curve), h("label", {}, "Max updates", maxUpdates),
    h("label", {}, "Seed", seed), h("label", { class: "check" }, approve, "Approve mode")),
  simFields, devFields,
  h("h3", {}, "Initial parameters ", h("span", { class: "muted small" }, "(allowed range below each)")),
  paramTable,
  h("h3", {}, "Per-phase options"), optTable, err,
  h("div", { class: "form-actions" },
    h("button", { type: "submit", class: "primary" }, "Create session")));
  return form;
}
