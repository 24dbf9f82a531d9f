// @ts-check
// Exact numeric fields: what is typed is what is sent. An empty or non-numeric entry is an
// error shown on that field, never 0.

const NUMBER = /^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/;

/**
 * @param {HTMLInputElement | HTMLSelectElement} input
 * @param {string | null | undefined} message the error shown on the field; empty clears it
 */
export function markField(input, message) {
  input.classList.toggle("invalid", !!message);
  input.setAttribute("aria-invalid", message ? "true" : "false");
  const host = input.parentElement;
  /** @type {HTMLElement | null} */
  let note = host ? host.querySelector(":scope > .field-error") : null;
  if (message && host && !note) {
    note = document.createElement("div");
    note.className = "field-error";
    input.after(note);
  }
  if (note) { note.textContent = message || ""; note.hidden = !message; }
}

// readNumber(input, {min, max, integer}) -> {ok: true, value} | {ok: false, error}
/**
 * @param {HTMLInputElement} input
 * @param {{min?: number | string | null, max?: number | string | null, integer?: boolean}} [limits]
 * @returns {{ok: boolean, value?: number, error?: string}} value when ok, else the error shown
 */
export function readNumber(input, { min, max, integer = false } = {}) {
  const raw = String(input.value ?? "").trim();
  let error = null;
  let value = null;
  if (input.validity && input.validity.badInput) error = "not a number";
  else if (raw === "") error = "required: enter a number";
  else if (!NUMBER.test(raw)) error = "not a number";
  else {
    value = Number(raw);
    if (!Number.isFinite(value)) error = "not a finite number";
    else if (integer && !Number.isInteger(value)) error = "a whole number is needed";
    else if (min !== undefined && min !== null && value < Number(min)) error = `below the minimum ${min}`;
    else if (max !== undefined && max !== null && value > Number(max)) error = `above the maximum ${max}`;
  }
  markField(input, error);
  return error ? { ok: false, error } : { ok: true, value };
}
