// @ts-check
// New-session form: plant, walking task, target curve, the phases to tune and the initial
// parameters (bounds shown) first; the tuner's internals (seed, state kind, initial
// policy) behind the "Engineering" disclosure with clinic defaults, each option explained. Produces an
// app.session.specs.SessionSpec body. prefill(from) starts it from an earlier session's final
// parameters (GET /api/sessions/{id}/start-from), optionally with its learned policy.
import { api, describe } from "./api.js";
import { h, toast, paramText, PHASES, PARAM_LABELS, TERMS, phaseLabel, plainName } from "./dom.js";
import { readNumber } from "./fields.js";

const FIELD_NAMES = { body_mass_kg: "mass", height_m: "height", side: "side",
  cadence_steps_per_min: "cadence" };

// The target curves in clinical words (Bovi et al. 2011; docs/research/normative/PROVENANCE.md); the
// speed classes are walking speed over body height.
const CURVE_LABELS = {
  adult_natural: "adult, own walking speed",
  adult_speed_XS: "adult, very slow walk (under 0.6 heights/s)",
  adult_speed_S: "adult, slow walk (0.6-0.8 heights/s)",
  adult_speed_M: "adult, moderate walk (0.8-1.0 heights/s)",
  adult_speed_L: "adult, fast walk (1.0 heights/s or more)",
  adult_step_ascent: "adult, stairs up",
  adult_step_descent: "adult, stairs down",
  young_natural: "young (6-17 y), own walking speed",
};

function optionSelect(name, values, kind, labels = {}) {
  return h("select", { name }, values.map((v) => h("option", { value: v,
    title: (TERMS.option_text[kind] || {})[v] || "" }, labels[v] || v)));
}

/**
 * @param {Record<string, any>} patient
 * @param {Record<string, any>} catalog
 * @param {(session: Record<string, any>) => void} onCreate
 */
export function newSessionForm(patient, catalog, onCreate) {
  const plantKind = h("select", { name: "plant_kind" },
    h("option", { value: "sim" }, "Simulated walker"), h("option", { value: "device" }, "Device"));
  const preset = h("select", { name: "preset" }, Object.keys(catalog.presets).map((p) =>
    h("option", { value: p, selected: p === (patient.preset || "default") }, plainName(p))));
  const pace = h("select", { name: "pace" },
    h("option", { value: "1" }, "real time"), h("option", { value: "2" }, "2× real time"),
    h("option", { value: "4" }, "4× real time"), h("option", { value: "0" }, "as fast as possible"));
  const useBody = h("input", { type: "checkbox", name: "use_patient_body", checked: true });
  const walks = h("p", { class: "walks small", id: "walks" });
  const address = h("input", { name: "address", value: "ws://127.0.0.1:8765" });
  const minKey = catalog.pairing_key_min_chars || 8;
  const pairing = h("input", { name: "pairing_key", placeholder: `pairing key (${minKey}+ characters)`,
    autocomplete: "off" });
  const simFields = h("div", {}, h("div", { class: "fields" }, h("label", {}, "Gait style (preset)", preset),
    h("label", {}, "Pace", pace), h("label", { class: "check" }, useBody, "walk the patient's body")), walks);
  const devFields = h("div", { class: "fields", hidden: true },
    h("label", { class: "grow" }, "Device address", address), h("label", {}, "Pairing key", pairing));
  const describeWalker = () => {
    const base = catalog.presets[preset.value];
    if (!useBody.checked) {
      walks.textContent = `Walks the preset '${preset.value}' as defined: ${base.body_mass_kg} kg, `
        + `${base.height_m} m, ${base.side} side, ${base.cadence_steps_per_min} steps/min (the patient's body is not used).`;
      return;
    }
    const pick = (k) => (patient[k] ?? base[k]);
    const own = ["body_mass_kg", "height_m", "side", "cadence_steps_per_min"].filter((k) => patient[k] != null);
    walks.textContent = `Walks the preset '${preset.value}' with ${pick("body_mass_kg")} kg, ${pick("height_m")} m, `
      + `${pick("side")} side, ${pick("cadence_steps_per_min")} steps/min`
      + (own.length ? ` (from the patient: ${own.map((k) => FIELD_NAMES[k]).join(", ")}).`
        : " (the patient record gives none of these: preset values).");
  };
  preset.addEventListener("change", describeWalker);
  useBody.addEventListener("change", describeWalker);
  describeWalker();
  plantKind.addEventListener("change", () => {
    simFields.hidden = plantKind.value !== "sim";
    devFields.hidden = plantKind.value !== "device";
  });
  const mode = optionSelect("mode", catalog.modes, "mode", TERMS.option_text.mode || {});
  const modeHint = h("span", { class: "muted small" });
  const showMode = () => { modeHint.textContent = (TERMS.option_text.mode || {})[mode.value] || ""; };
  mode.addEventListener("change", showMode);
  showMode();
  const curve = h("select", { name: "target_curve" }, catalog.curves.map((c) =>
    h("option", { value: c, selected: c === "adult_natural" }, CURVE_LABELS[c] || plainName(c))));
  const maxUpdates = h("input", { name: "max_updates", type: "number", min: 1, max: 10000,
    value: catalog.max_updates_default });
  const seed = h("input", { name: "seed", type: "number", min: 0, value: 0 });
  const approve = h("input", { name: "approve_mode", type: "checkbox" });
  // virtual twin warm start (docs/dev/app.md): tune a sim twin of the patient record first
  const twin = h("input", { name: "twin", type: "checkbox" });

  // Initial parameters with their bounds, shown at display resolution; exact: the unrounded
  // values they were filled in from (the start set, or an earlier session's final set).
  const inputs = {};
  const exact = {};
  const paramRows = PHASES.map((ph) => h("tr", {}, h("th", { title: TERMS.phase_names[ph] }, ph),
    ...catalog.param_names.map((n) => {
      const [lo, hi] = catalog.bounds[ph][n];
      const inp = h("input", { type: "text", inputmode: "decimal", title: `allowed [${lo}, ${hi}]`,
        value: paramText(n, catalog.start_params[ph][n]), name: `${ph}.${n}`, class: "num", autocomplete: "off" });
      inputs[`${ph}.${n}`] = inp;
      exact[`${ph}.${n}`] = catalog.start_params[ph][n];
      return h("td", {}, inp, h("div", { class: "bounds" }, `[${lo}, ${hi}]`));
    })));
  const paramTable = h("table", { class: "grid compact" }, h("thead", {}, h("tr", {},
    h("th", {}, "Phase"), ...catalog.param_names.map((n) => h("th", {}, PARAM_LABELS[n])))),
  h("tbody", {}, paramRows));

  // Per-phase options, each value explained.
  const policySelects = [];
  const tunes = [];
  const opts = {};
  const optRows = PHASES.map((ph) => {
    const tune = h("input", { type: "checkbox", checked: true, name: `${ph}.tune` });
    const features = optionSelect(`${ph}.features`, catalog.features, "features");
    const init = optionSelect(`${ph}.initial_policy`, catalog.initial_policies, "initial_policy");
    const policy = h("select", { name: `${ph}.policy_id`, disabled: true },
      h("option", { value: "" }, "–"));
    init.addEventListener("change", () => { policy.disabled = init.value !== "pretrained"; });
    policySelects.push(policy);
    opts[ph] = { tune, features, init, policy };
    tunes.push(h("label", { class: "check" }, tune, phaseLabel(ph)));
    return h("tr", {}, h("th", {}, phaseLabel(ph)), h("td", { dataset: { label: "State kind" } }, features),
      h("td", { dataset: { label: "Initial policy" } }, init),
      h("td", { dataset: { label: "Pre-trained policy" } }, policy));
  });
  const optTable = h("div", { class: "scroll-x" }, h("table", { class: "grid compact", id: "phase-options" },
    h("thead", {}, h("tr", {}, ...["Phase", "State kind", "Initial policy",
      "Pre-trained policy"].map((t) => h("th", {}, t)))), h("tbody", {}, optRows)));
  const legend = h("dl", { class: "legend small", id: "option-legend" },
    ...["features", "initial_policy"].flatMap((kind) =>
      Object.entries(TERMS.option_text[kind] || {}).flatMap(([k, text]) => [
        h("dt", {}, k), h("dd", {}, text)])));
  api("GET", "/api/policies").then((list) => {
    for (const sel of policySelects) {
      for (const p of list) sel.append(h("option", { value: p.id }, p.label || p.id.slice(0, 8)));
    }
  }).catch(() => {});

  // Start from an earlier session.
  let from = null;
  const carry = h("input", { type: "checkbox", name: "carry_policy", id: "carry-policy" });
  const fromBox = h("div", { class: "from-box", id: "start-from-box", hidden: true });

  const err = h("p", { class: "error", hidden: true });
  const form = h("form", { class: "card", id: "new-session", onsubmit: async (ev) => {
    ev.preventDefault();
    err.hidden = true;
    if (plantKind.value === "device" && pairing.value.length < minKey) {
      err.textContent = `The pairing key has ${pairing.value.length} characters: enter the key shown by the device (at least ${minKey}).`;
      err.hidden = false;
      pairing.focus();
      return;
    }
    // exact values: an empty or non-numeric field is an error on that field, never 0
    const bad = [];
    const initial = {};
    for (const ph of PHASES) {
      initial[ph] = {};
      for (const n of catalog.param_names) {
        const [lo, hi] = catalog.bounds[ph][n];
        const r = readNumber(inputs[`${ph}.${n}`], { min: lo, max: hi });
        // a box left as filled in (rounded for display) starts from the exact value
        const given = exact[`${ph}.${n}`];
        if (r.ok) initial[ph][n] = given !== undefined && inputs[`${ph}.${n}`].value === paramText(n, given) ? given : r.value; else bad.push(`${ph} ${PARAM_LABELS[n]}: ${r.error}`);
      }
    }
    const maxU = readNumber(maxUpdates, { min: 1, max: 10000, integer: true });
    if (!maxU.ok) bad.push(`Most tuning steps: ${maxU.error}`);
    const seedV = readNumber(seed, { min: 0, integer: true });
    if (!seedV.ok) bad.push(`Seed: ${seedV.error}`);
    if (!seedV.ok) /** @type {HTMLDetailsElement} */ (form.querySelector("#session-engineering")).open = true;
    if (bad.length) {
      err.textContent = `Not created: ${bad.join("; ")}`;
      err.hidden = false;
      return;
    }
    const phases = {};
    for (const ph of PHASES) {
      const o = opts[ph];
      phases[ph] = { tune: o.tune.checked, features: o.features.value,
        initial_policy: o.init.value,
        policy_id: o.init.value === "pretrained" ? (o.policy.value || null) : null };
    }
    const plant = plantKind.value === "sim"
      ? { kind: "sim", preset: preset.value, pace: Number(pace.value) || null,
        use_patient_body: useBody.checked }
      : { kind: "device", address: address.value, pairing_key: pairing.value };
    try {
      if (from && carry.checked) {
        const { policy_id: pid } = await api("POST", `/api/sessions/${from.session_id}/carry-policy`);
        for (const ph of from.policy_phases) {
          phases[ph] = { ...phases[ph], initial_policy: "pretrained", policy_id: pid };
        }
      }
      const spec = { patient_id: patient.id, plant, mode: mode.value, target_curve: curve.value,
        initial_params: initial, phases, max_updates: maxU.value,
        approve_mode: approve.checked, seed: seedV.value,
        twin: twin.checked ? {} : null };
      await onCreate(spec);
    } catch (e) {
      err.textContent = describe(e); err.hidden = false; toast(describe(e));
    }
  } },
  h("h2", {}, "New tuning session"), fromBox,
  h("div", { class: "fields" }, h("label", {}, "Plant", plantKind), h("label", {}, "Walking task", mode, modeHint),
    h("label", {}, "Target curve", curve), h("label", {}, "Most tuning steps", maxUpdates),
    h("label", { class: "check", title: "off: each change goes to the knee at once; the live view then lists what to watch for" },
      approve, "Approve mode (each change waits for you)"),
    h("label", { class: "check", title: "before the patient walks, tune a simulated twin built from the patient's mass, height, side and cadence, and start from its parameters (a few minutes)" },
      twin, "Start from a virtual twin")),
  simFields, devFields,
  h("h3", {}, "Phases to tune"), h("div", { class: "fields", id: "phases-to-tune" }, tunes),
  h("h3", {}, "Initial parameters ", h("span", { class: "muted small" }, "(allowed range below each)")),
  h("div", { class: "scroll-x" }, paramTable),
  h("details", { class: "eng", id: "session-engineering" },
    h("summary", {}, "Engineering ", h("span", { class: "muted small" }, "(tuner internals: the defaults suit a clinic)")),
    h("div", { class: "fields" }, h("label", {}, "Seed (random generator)", seed)),
    optTable, legend), err,
  h("div", { class: "form-actions" },
    h("button", { type: "submit", class: "primary" }, "Create session")));

  form.prefill = (data) => {
    from = data;
    for (const ph of PHASES) for (const n of catalog.param_names) {
      if (data.initial_params && data.initial_params[ph]) {
        exact[`${ph}.${n}`] = data.initial_params[ph][n];
        inputs[`${ph}.${n}`].value = paramText(n, data.initial_params[ph][n]);
      }
    }
    if (data.mode) mode.value = data.mode;
    if (data.target_curve) curve.value = data.target_curve;
    if (data.plant && data.plant.kind === "sim") {
      plantKind.value = "sim"; preset.value = data.plant.preset;
      plantKind.dispatchEvent(new Event("change"));
      describeWalker();
    }
    for (const ph of PHASES) {
      const o = (data.phases || {})[ph];
      if (o) { opts[ph].tune.checked = o.tune; opts[ph].features.value = o.features; }
    }
    carry.checked = false;
    carry.disabled = !(data.policy_phases || []).length;
    fromBox.replaceChildren(
      h("b", {}, `Starting from session ${data.session_id.slice(0, 8)}: its final parameters are filled in below. `),
      h("label", { class: "check" }, carry, "also start from its learned policy",
        h("span", { class: "muted small" }, carry.disabled ? " (it has none yet)"
          : ` (${data.policy_phases.join(", ")})`)),
      h("button", { type: "button", class: "ghost", onclick: () => { from = null; fromBox.hidden = true; } }, "Cancel"));
    fromBox.hidden = false;
    form.scrollIntoView({ block: "start" });
  };
  return form;
}
