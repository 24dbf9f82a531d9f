// @ts-check
// Patient fields shared by "New patient" and "Edit patient": name, sim preset (gait style),
// side, mass, height, cadence, notes, and the clinical record (app/clinic/record.py: age, sex,
// amputation level, etiology, K-level, time since amputation, residual-limb length, socket,
// suspension, knee and foot components, clinical notes). value() gives a PatientIn /
// PatientPatch body; the clinical record is sent whole (a PATCH replaces it).
import { h } from "./dom.js";

const CHOICES = {
  sex: [["female", "female"], ["male", "male"], ["intersex", "intersex"], ["not_stated", "not stated"]],
  amputation_level: [["transfemoral", "transfemoral"], ["knee_disarticulation", "knee disarticulation"],
    ["hip_disarticulation", "hip disarticulation"]],
  etiology: [["vascular", "vascular (incl. diabetes)"], ["trauma", "trauma"], ["cancer", "cancer"],
    ["infection", "infection"], ["congenital", "congenital"], ["other", "other"]],
  k_level: [["K0", "K0: no safe ambulation"], ["K1", "K1: household walker"],
    ["K2", "K2: limited community walker"], ["K3", "K3: community walker"],
    ["K4", "K4: high activity"]],
  suspension: [["suction", "suction"], ["elevated_vacuum", "elevated vacuum"], ["pin_lock", "pin lock"],
    ["lanyard", "lanyard"], ["belt", "belt"], ["osseointegration", "osseointegration"], ["other", "other"]],
};
// [field, label, kind, min, max, step] in display order; kind "int" | "num" | "text" | "choice"
const CLINICAL = [
  ["age_years", "Age (years)", "int", 1, 120, "1"],
  ["sex", "Sex", "choice"],
  ["amputation_level", "Amputation level", "choice"],
  ["etiology", "Etiology", "choice"],
  ["k_level", "K-level (MFCL)", "choice"],
  ["time_since_amputation_years", "Time since amputation (years)", "num", 0, 110, "0.1"],
  ["residual_limb_length_cm", "Residual-limb length (cm)", "num", 0, 60, "0.5"],
  ["socket", "Socket", "text"],
  ["suspension", "Suspension", "choice"],
  ["knee_component", "Knee component", "text"],
  ["foot_component", "Foot component", "text"],
  ["notes", "Clinical notes", "text"],
];

/**
 * @param {Array<any>} field [name, label, kind, min, max, step] (CLINICAL)
 * @param {any} v the recorded value
 */
function clinicalInput([name, , kind, min, max, step], v) {
  const attrs = { name: `clinical.${name}`, id: `clinical-${name}` };
  if (kind === "choice") {
    return h("select", attrs, h("option", { value: "", selected: v == null }, "–"),
      CHOICES[name].map(([value, label]) => h("option", { value, selected: v === value }, label)));
  }
  if (kind === "text") {
    return h("input", { ...attrs, maxlength: name === "notes" ? 4000 : 200, value: v ?? "" });
  }
  return h("input", { ...attrs, type: "number", min, max, step, value: v ?? "" });
}

/**
 * @param {Record<string, any>} catalog
 * @param {Record<string, any>} [p] the patient shown (empty for a new one)
 */
export function patientFields(catalog, p = {}) {
  const num = (name, min, max, step, ph, v) => h("input", { name, type: "number", min, max, step,
    placeholder: ph, value: v ?? "" });
  const rec = p.clinical || {};
  const clinical = Object.fromEntries(CLINICAL.map((c) => [c[0], clinicalInput(c, rec[c[0]])]));
  const f = {
    name: h("input", { name: "name", required: true, maxlength: 120, placeholder: "Name or pseudonym",
      value: p.name || "" }),
    preset: h("select", { name: "preset", title: "the simulated walker's gait style" },
      Object.keys(catalog.presets).map((x) => h("option", { value: x,
        selected: x === (p.preset || "default") }, x))),
    side: h("select", { name: "side" }, ["right", "left"].map((x) => h("option", { value: x,
      selected: x === (p.side || "right") }, x))),
    mass: num("body_mass_kg", 20, 250, "0.1", "75", p.body_mass_kg),
    height: num("height_m", 1.0, 2.3, "0.01", "1.75", p.height_m),
    cadence: num("cadence_steps_per_min", 40, 160, "1", "108", p.cadence_steps_per_min),
    notes: h("input", { name: "notes", maxlength: 4000, placeholder: "Notes", value: p.notes || "" }),
  };
  const record = h("fieldset", { class: "clinical", id: "clinical-record" },
    h("legend", {}, "Clinical record"),
    h("div", { class: "fields" }, CLINICAL.map((c) => h("label",
      { class: c[2] === "text" ? "grow" : "" }, c[1], clinical[c[0]]))),
    h("p", { class: "muted small" }, "The simulated walker uses mass, height, side and cadence; "
      + "the clinical record is for the chart and the report."));
  const nodes = [
    h("label", {}, "Name", f.name), h("label", {}, "Sim preset (gait style)", f.preset),
    h("label", {}, "Prosthetic side", f.side), h("label", {}, "Mass (kg)", f.mass),
    h("label", {}, "Height (m)", f.height), h("label", {}, "Cadence (steps/min)", f.cadence),
    h("label", { class: "grow" }, "Notes", f.notes), record,
  ];
  return {
    nodes,
    fields: { ...f, clinical },
    value(patch = false) {
      const body = { name: f.name.value.trim(), preset: f.preset.value, side: f.side.value,
        notes: f.notes.value };
      for (const [k, el] of /** @type {[string, HTMLInputElement][]} */ ([["body_mass_kg", f.mass],
        ["height_m", f.height], ["cadence_steps_per_min", f.cadence]])) {
        if (el.value !== "") body[k] = Number(el.value);
        else if (patch) body[k] = null;
      }
      body.clinical = {};
      for (const [name, , kind] of CLINICAL) {
        const v = clinical[name].value.trim();
        if (v === "") continue;
        body.clinical[name] = kind === "int" || kind === "num" ? Number(v) : v;
      }
      return body;
    },
  };
}
