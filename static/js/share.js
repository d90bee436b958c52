// The share dialog of an archived scenario (ACCESS.md): who may see it (the whole team, or
// only its owner, the people it is shared with and admins) and each person's level,
// sent as `PUT /api/v1/scenarios/{id}/access`. Only offered to those with `manage` access.

import * as api from "./api.js";
import { clearFieldErrors, h, nextId, problemList, showFieldErrors } from "./dom.js";

const LEVELS = [
  ["read", "read (see it, run it)"],
  ["edit", "edit (save new versions)"],
  ["manage", "manage (share, rename, delete)"],
];

/** One line on who may see `scenario` and whom it is shared with. */
export function visibilityText(scenario) {
  const grants = scenario.grants || [];
  const shared = grants.length ? `; shared with ${grants.map((g) => `${g.user} (${g.level})`).join(", ")}` : "";
  if (scenario.visibility === "private") return `Private: its owner, admins and those it is shared with${shared}`;
  if (scenario.visibility === "team") return `Visible to the whole team${shared}`;
  return shared ? shared.slice(2) : "";
}

/** Opens the dialog on `scenario`; `onSaved({visibility, grants})` after the server stored them. */
export function openShareDialog(scenario, onSaved) {
  const problems = h("div", { class: "problems", role: "alert" });
  const visibilityId = nextId("vis");
  const radio = (value, label) => {
    const id = `${visibilityId}-${value}`;
    return h("span", { class: "choice" }, h("input", { type: "radio", name: visibilityId, id, value, checked: (scenario.visibility || "team") === value }), " ", h("label", { for: id }, label));
  };
  const rows = h("tbody");
  const addRow = (grant) => {
    const user = h("input", { type: "text", value: grant.user || "", autocomplete: "off", spellcheck: "false", class: "grant-user" });
    const level = h("select", { class: "grant-level" }, ...LEVELS.map(([value, label]) => h("option", { value, selected: value === (grant.level || "read") }, label)));
    const remove = h("button", { type: "button", class: "small danger", onclick: () => {
      row.remove();
      renumber();
    } }, "Remove");
    const row = h(
      "tr",
      { class: "grant" },
      h("td", { class: "grant-user-cell" }, user, h("p", { class: "field-error", role: "alert" })),
      h("td", { class: "grant-level-cell" }, level, h("p", { class: "field-error", role: "alert" })),
      h("td", {}, remove),
    );
    rows.append(row);
    renumber();
    return user;
  };
  /** Each row's cells carry the API's field names (`grants[i].user`), for its errors. */
  function renumber() {
    [...rows.querySelectorAll("tr.grant")].forEach((row, i) => {
      row.dataset.field = `grants[${i}]`;
      row.querySelector(".grant-user-cell").dataset.field = `grants[${i}].user`;
      row.querySelector(".grant-level-cell").dataset.field = `grants[${i}].level`;
      row.querySelector(".grant-user").setAttribute("aria-label", `person ${i + 1}: user name`);
      row.querySelector(".grant-level").setAttribute("aria-label", `person ${i + 1}: access level`);
      row.querySelector("button").setAttribute("aria-label", `remove person ${i + 1}`);
    });
    empty.hidden = rows.children.length > 0;
  }
  const empty = h("p", { class: "hint" }, "Not shared with anyone by name.");
  for (const grant of scenario.grants || []) addRow(grant);

  const saveButton = h("button", { type: "submit", class: "primary" }, "Save");
  const dialog = h(
    "dialog",
    { class: "card archive-dialog share-dialog", "aria-labelledby": "share-title" },
    h(
      "form",
      { method: "dialog", onsubmit: submit, novalidate: true },
      h("h3", { id: "share-title" }, `Share “${scenario.name}”`),
      h(
        "fieldset",
        { class: "field", dataset: { field: "visibility" } },
        h("legend", {}, "Who may see it"),
        radio("team", "the whole team"),
        radio("private", "only its owner, admins and the people below"),
        h("p", { class: "field-error", role: "alert" }),
      ),
      h(
        "fieldset",
        { class: "field", dataset: { field: "grants" } },
        h("legend", {}, "People"),
        h("table", { class: "compact grants", id: "share-grants" }, h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "User"), h("th", { scope: "col" }, "Level"), h("th", { scope: "col" }, ""))), rows),
        empty,
        h("p", {}, h("button", { type: "button", class: "small", id: "share-add", onclick: () => addRow({}).focus() }, "Add person")),
        h("p", { class: "field-error", role: "alert" }),
        h("p", { class: "hint" }, `The owner (${scenario.owner || "who created it"}) and admins may always manage it.`),
      ),
      problems,
      h("div", { class: "actions" }, saveButton, h("button", { type: "button", onclick: () => dialog.close() }, "Cancel")),
    ),
  );
  renumber();
  dialog.addEventListener("close", () => dialog.remove());
  document.body.append(dialog);
  dialog.showModal();

  async function submit(event) {
    event.preventDefault();
    clearFieldErrors(dialog);
    problems.replaceChildren();
    const grants = [...rows.querySelectorAll("tr.grant")].map((row) => ({ user: row.querySelector(".grant-user").value.trim(), level: row.querySelector(".grant-level").value }));
    const blank = grants.flatMap((g, i) => (g.user ? [] : [{ field: `grants[${i}].user`, message: "enter a user name, or remove this row" }]));
    if (blank.length) {
      showFieldErrors(dialog, blank);
      return;
    }
    const visibility = dialog.querySelector(`input[name="${visibilityId}"]:checked`)?.value || "team";
    saveButton.disabled = true;
    try {
      const stored = await api.setScenarioAccess(scenario.id, { visibility, grants });
      onSaved(stored);
      dialog.close();
    } catch (e) {
      const unplaced = e instanceof api.ApiError ? showFieldErrors(dialog, e.errors) : [];
      if (unplaced.length || !e.errors?.length) problems.replaceChildren(problemList(e instanceof api.ApiError ? e.message : `Could not reach the server: ${e.message}`, unplaced));
    } finally {
      saveButton.disabled = false;
    }
  }
}
