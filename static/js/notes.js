// @ts-check
// Session notes: list, add, edit (each change audited on the server). refresh() is called on
// load and on every `note` stream message, so every open tab shows the same notes.
import { api, describe } from "./api.js";
import { h, when, toast } from "./dom.js";

/** @param {string} sid */
export function notesPanel(sid) {
  const list = h("ol", { class: "notes", id: "notes-list" });
  const text = h("textarea", { id: "note-text", rows: 2, maxlength: 4000,
    placeholder: "Write a note about this visit (saved with the session and in its report)" });
  const add = h("button", { class: "primary", id: "btn-note-add", onclick: async () => {
    if (!text.value.trim()) { toast("Write the note first"); text.focus(); return; }
    try {
      await api("POST", `/api/sessions/${sid}/notes`, { text: text.value });
      text.value = "";
      await refresh();
    } catch (e) { toast(describe(e)); }
  } }, "Add note");
  const el = h("details", { class: "card", id: "notes", open: true },
    h("summary", {}, "Notes"), list, text, h("div", { class: "form-actions" }, add));

  function item(n) {
    const body = h("div", { class: "note-text" }, n.text);
    const meta = h("div", { class: "muted small" }, `${n.author} · ${when(n.created_at)}`,
      n.edited_by ? ` · edited by ${n.edited_by} ${when(n.updated_at)}` : "");
    const li = h("li", { dataset: { noteId: n.id } }, meta, body);
    const edit = h("button", { class: "ghost small-btn", onclick: () => {
      const area = h("textarea", { rows: 2, maxlength: 4000 }, n.text);
      const save = h("button", { class: "primary small-btn", onclick: async () => {
        try {
          await api("PATCH", `/api/sessions/${sid}/notes/${n.id}`, { text: area.value });
          await refresh();
        } catch (e) { toast(describe(e)); }
      } }, "Save");
      li.replaceChildren(meta, area, h("div", { class: "form-actions" }, save,
        h("button", { class: "ghost small-btn", onclick: () => refresh() }, "Cancel")));
      area.focus();
    } }, "Edit");
    li.append(edit);
    return li;
  }
  async function refresh() {
    try {
      const notes = await api("GET", `/api/sessions/${sid}/notes`);
      list.replaceChildren(...notes.map(item));
      if (!notes.length) list.append(h("li", { class: "muted" }, "No notes yet."));
    } catch (e) { toast(describe(e)); }
  }
  return { el, refresh };
}
