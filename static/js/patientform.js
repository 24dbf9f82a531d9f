// @ts-check
// Patient fields shared by "New patient" and "Edit patient": name, sim preset (gait style),
// side, mass, height, cadence, notes. value() gives a PatientIn / PatientPatch body.
import { h } from "./dom.js";

/**
 * @param {Record<string, any>} catalog
 * @param {Record<string, any>} [p] the patient shown (empty for a new one)
 */
export function patientFields(catalog, p = {}) {
  const num = (name, min, max, step, ph, v) => h("input", { name, type: "number", min, max, step,
    placeholder: ph, value: v ?? "" });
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
  const nodes = [
    h("label", {}, "Name", f.name), h("label", {}, "Sim preset (gait style)", f.preset),
    h("label", {}, "Prosthetic side", f.side), h("label", {}, "Mass (kg)", f.mass),
    h("label", {}, "Height (m)", f.height), h("label", {}, "Cadence (steps/min)", f.cadence),
    h("label", { class: "grow" }, "Notes", f.notes),
  ];
  return {
    nodes,
    fields: f,
    value(patch = false) {
      const body = { name: f.name.value.trim(), preset: f.preset.value, side: f.side.value,
        notes: f.notes.value };
      for (const [k, el] of /** @type {[string, HTMLInputElement][]} */ ([["body_mass_kg", f.mass],
        ["height_m", f.height], ["cadence_steps_per_min", f.cadence]])) {
        if (el.value !== "") body[k] = Number(el.value);
        else if (patch) body[k] = null;
      }
      return body;
    },
  };
}
