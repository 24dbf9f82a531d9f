// @ts-check
// Emergency stop, the permanent link / safety indicator beside it, the release of a latch
// (after showing what the knee will be set to) and the banners of faults and stops.
import { api, describe } from "./api.js";
import { h, toast, paramText, PHASES, PARAM_LABELS } from "./dom.js";

const BANNER_KINDS = new Set(["device_fault", "estop", "estop_confirmed", "estop_released",
  "implausible_cycle", "link_lost", "link_restored"]);

/**
 * @param {string} sid
 * @param {Record<string, any>} session the session view (GET /api/sessions/{id})
 * @param {{onStatus?: (status: Record<string, any>) => void}} [options]
 */
export function safetyPanel(sid, session, { onStatus } = {}) {
  let state = { ...(session.safety || {}), state: session.state };
  const indicator = h("span", { id: "safety-indicator", class: "indicator", role: "status" });
  const releaseBox = h("div", { class: "confirm-box", id: "release-confirm", hidden: true });
  const releaseBtn = h("button", { id: "btn-release", hidden: true, onclick: () => showRelease() },
    "Release emergency stop…");
  // the button's own face says LATCHED once the knee is latched (a distinct look, app.css)
  const estopLabel = h("span", { class: "estop-label" }, "EMERGENCY STOP");
  const estop = h("button", { id: "btn-estop", class: "estop",
    title: "Emergency stop: the knee latches on its safe parameters and stops walking until released",
    onclick: () => press() }, estopLabel);
  const banners = h("div", { id: "banners" });
  const el = h("div", { class: "estop-box" }, estop, indicator, releaseBtn);

  function render() {
    let text = "no plant";
    let cls = "off";
    if (state.latched) {
      text = state.confirmed === false ? "LATCHED · not yet confirmed" : "LATCHED";
      cls = "latched";
    } else if (state.link === "lost") { text = "link lost"; cls = "lost"; }
    else if (state.link === "linked") { text = "linked"; cls = "linked"; }
    indicator.textContent = text;
    indicator.className = `indicator ${cls}`;
    releaseBtn.hidden = !state.latched;
    estop.classList.toggle("latched", !!state.latched);
    estopLabel.textContent = state.latched ? "LATCHED" : "EMERGENCY STOP";
  }

  function banner(kind, message, sticky) {
    const b = h("div", { class: `banner banner-${kind}`, role: "alert" }, h("b", {}, kind.replace(/_/g, " ")),
      " ", message, h("button", { class: "ghost close", title: "dismiss", onclick: () => b.remove() }, "×"));
    banners.prepend(b);
    while (banners.children.length > 6) banners.lastChild.remove();
    if (!sticky) setTimeout(() => b.remove(), 20000);
  }

  async function press() {
    window.dispatchEvent(new CustomEvent("kneetune:estop")); // an open question closes
    const before = state.state;
    try {
      // the session's stop capability: the e-stop goes through even when the login expired
      const cap = state.stop_capability ? { "X-Kneetune-Stop": state.stop_capability } : {};
      const s = await api("POST", `/api/sessions/${sid}/estop`, undefined, cap);
      if (before === "estopped") {
        toast("The session has already stopped: the knee holds its safe parameters (latched stop sent again).", "info");
      }
      update({ ...(s.safety || {}), state: s.state });
      if (onStatus) onStatus(s);
      if (s.estop && s.estop.confirmed === false) {
        banner("estop", "sent but NOT YET CONFIRMED: the link is down; it is re-sent on reconnection before anything else", true);
      }
    } catch (e) {
      if (e.status === 409) toast("The session has already stopped: the knee holds its safe parameters.", "info");
      else toast(describe(e));
    }
  }

  async function showRelease() {
    let s;
    try { s = await api("GET", `/api/sessions/${sid}`); } catch (e) { toast(describe(e)); return; }
    const params = s.safety && s.safety.release_params;
    const latch = s.safety && s.safety.latch;  // the latch shown: a newer e-stop refuses this release
    if (!params || !latch) { toast("What the knee will be set to is unknown here: reload the page"); return; }
    const rows = PHASES.map((ph) => h("tr", {}, h("th", {}, ph),
      ...Object.keys(PARAM_LABELS).map((n) => h("td", {}, paramText(n, params[ph][n])))));
    releaseBox.replaceChildren(
      h("b", {}, "Release the emergency stop? The knee will be set to its safe parameters:"),
      h("table", { class: "grid compact", id: "release-params" }, h("thead", {}, h("tr", {}, h("th", {}, ""),
        ...Object.values(PARAM_LABELS).map((l) => h("th", {}, l)))), h("tbody", {}, rows)),
      h("div", { class: "form-actions" },
        h("button", { class: "primary", id: "btn-release-confirm", onclick: async () => {
          try {
            const r = await api("POST", `/api/sessions/${sid}/release-estop`, { params, latch });
            releaseBox.hidden = true;
            update({ ...(r.safety || {}), state: r.state });
            toast("Emergency stop released: the knee is on its safe set", "ok");
          } catch (e) { toast(describe(e)); }
        } }, "Release: set the knee to these parameters"),
        h("button", { onclick: () => { releaseBox.hidden = true; } }, "Cancel")));
    releaseBox.hidden = false;
  }

  function update(next) { state = { ...state, ...next }; render(); }

  function onEvent(e) {
    if (!BANNER_KINDS.has(e.kind)) return;
    const sticky = e.kind === "estop" || (e.kind === "device_fault" && /fatal/.test(e.message));
    banner(e.kind, e.message, sticky);
    if (e.kind === "estop") update({ latched: true });
    if (e.kind === "estop_confirmed") update({ latched: true, confirmed: true });
    if (e.kind === "estop_released") {
      // the latch is gone: its banners would now say something untrue
      for (const b of banners.querySelectorAll(".banner-estop, .banner-estop_confirmed")) b.remove();
      update({ latched: false });
    }
  }

  render();
  return { el, banners, releaseBox, update, onEvent, estop, get latched() { return !!state.latched; } };
}
