// The scenario-archive picker (API "Scenario archive", issue 5). Kept apart from the editor so
// the archive can grow here: the editor only hands over a slot and takes back
// `{scenario, label, source, archived: {scenario_id, version}}`. Where the server has no
// archive (404), the slot stays hidden.

import * as api from "./api.js";
import { h } from "./dom.js";

export async function mountArchivePicker(slot, onPick) {
  let listing;
  try {
    listing = await api.listScenarios({ limit: 100 });
  } catch (e) {
    if (!(e instanceof api.ApiError) || e.status !== 404) console.warn("scenario archive unavailable:", e.message);
    slot.hidden = true;
    return;
  }
  const items = listing?.items || [];
  const select = h(
    "select",
    { id: "archive" },
    h("option", { value: "" }, items.length ? "— choose —" : "(archive is empty)"),
    ...items.map((s) => {
      const version = s.latest_version ?? s.version;
      return h("option", { value: s.id }, version ? `${s.name} (v${version})` : s.name);
    }),
  );
  const error = h("p", { class: "field-error", role: "alert" });
  select.addEventListener("change", async () => {
    error.textContent = "";
    if (!select.value) return;
    try {
      const doc = await api.getScenario(select.value);
      onPick({
        scenario: doc.scenario,
        label: doc.name,
        source: `archive ${doc.name}${doc.version ? ` v${doc.version}` : ""}`,
        archived: { scenario_id: doc.id, version: doc.version },
      });
    } catch (e) {
      error.textContent = `Could not load it: ${e.message}`;
    }
  });
  slot.replaceChildren(h("label", { for: "archive" }, "Archived scenario"), select, error);
  slot.hidden = false;
}
