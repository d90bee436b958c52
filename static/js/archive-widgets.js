// The archive's pieces other views show: the editor's picker of archived scenarios and its
// "save to archive" dialog, and on a job the link to the archived version it ran and "run again".

import * as api from "./api.js";
import { h, nextId, problemList } from "./dom.js";
import { run } from "./jobs.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

const archivedSource = (doc) => `archive ${doc.name} v${doc.version}`;
const parseTags = (text) => text.split(",").map((t) => t.trim()).filter(Boolean);

/** What the editor loads for version `doc` of an archived scenario. */
export function picked(doc, analysis) {
  return {
    scenario: doc.scenario,
    analysis,
    label: doc.name,
    source: archivedSource(doc),
    archived: { scenario_id: doc.id, version: doc.version },
  };
}

/**
 * The editor's archive slot: a picker of archived scenarios and, with `current` (a function
 * returning `{scenario, analysis, archived}` or null if the editor's JSON does not parse), a
 * "Save to archive…" button. `onPick` takes `{scenario, analysis, label, source, archived}`.
 * Where the server has no archive (404), the slot stays hidden.
 */
export async function mountArchivePicker(slot, onPick, current) {
  let listing, limits;
  try {
    [listing, limits] = await Promise.all([api.listScenarios({ limit: 100 }), api.limits()]);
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
    ...items.map((s) => h("option", { value: s.id }, `${s.name} (v${s.latest_version})`)),
  );
  const error = h("p", { class: "field-error", role: "alert" });
  select.addEventListener("change", async () => {
    error.textContent = "";
    if (!select.value) return;
    try {
      const doc = await api.getScenario(select.value);
      onPick(picked(doc, current?.()?.analysis));
    } catch (e) {
      error.textContent = `Could not load it: ${e.message}`;
    }
  });
  const save = current
    ? h("button", session.guard({ type: "button", class: "small", id: "save-to-archive", onclick: () => openSaveDialog(current, onPick, error, limits) }, session.needsRole("editor")), "Save to archive…")
    : null;
  slot.replaceChildren(h("label", { for: "archive" }, "Archived scenario"), select, save, error);
  slot.hidden = false;
}

/** The "save to archive" dialog: a new scenario, or a new version of the one loaded; `limits` from `api.limits()`. */
async function openSaveDialog(current, onPick, error, limits) {
  const now = current();
  if (!now?.scenario) {
    error.textContent = "Fix the scenario JSON first.";
    return;
  }
  let base = null;
  if (now.archived) {
    try {
      base = await api.getScenario(now.archived.scenario_id);
    } catch {
      base = null; // deleted meanwhile: it can only be saved as a new scenario
    }
  }
  // A new version needs edit access to the scenario; renaming it needs manage (ACCESS.md).
  const versionRefusal = base ? session.scenarioReason(base, "edit") : null;
  const renameRefusal = base ? session.scenarioReason(base, "manage") : null;
  const mayVersion = Boolean(base) && !versionRefusal;
  const ids = { name: nextId("a"), description: nextId("a"), tags: nextId("a") };
  const field = (key, label, control, hint) => h("div", { class: "field", dataset: { field: key } }, h("label", { for: ids[key] }, label), control, hint, h("p", { class: "field-error", role: "alert" }));
  const name = h("input", { type: "text", id: ids.name, maxlength: limits.nameChars, value: base?.name || "", required: true });
  const description = h("textarea", { id: ids.description, rows: "3", maxlength: limits.descriptionChars }, base?.description || "");
  const tags = h("input", { type: "text", id: ids.tags, value: (base?.tags || []).join(", "), placeholder: limits.tagsCount ? `comma separated, at most ${limits.tagsCount}` : "comma separated" });
  const nameHint = h("p", { class: "hint", id: nextId("a") });
  const asVersion = h("input", { type: "radio", name: "save-as", id: "save-as-version", checked: mayVersion, disabled: !mayVersion });
  const asNew = h("input", { type: "radio", name: "save-as", id: "save-as-new", checked: !mayVersion });
  /** With edit but not manage access, a new version keeps the scenario's name. */
  const lockName = () => {
    const locked = asVersion.checked && Boolean(renameRefusal);
    name.readOnly = locked;
    if (locked) name.value = base.name;
    nameHint.textContent = locked ? `Renaming ${renameRefusal}.` : "";
  };
  asVersion.addEventListener("change", lockName);
  asNew.addEventListener("change", lockName);
  const versionLabel = !base
    ? "as a new version (load an archived scenario first)"
    : versionRefusal
      ? `as version ${base.latest_version + 1} of “${base.name}” — not available: ${versionRefusal}`
      : `as version ${base.latest_version + 1} of “${base.name}”`;
  const problems = h("div", { class: "problems", role: "alert" });
  const dialog = h(
    "dialog",
    { class: "card archive-dialog", "aria-labelledby": "save-title" },
    h(
      "form",
      { method: "dialog", onsubmit: submit },
      h("h3", { id: "save-title" }, "Save to the scenario archive"),
      h(
        "p",
        {},
        asVersion, " ", h("label", { for: "save-as-version" }, versionLabel),
        h("br"),
        asNew, " ", h("label", { for: "save-as-new" }, "as a new scenario"),
      ),
      field("name", "Name (unique in the archive)", name, nameHint),
      field("description", "Description", description),
      field("tags", "Tags", tags),
      h("p", { class: "hint" }, `Saved as ${session.current()?.user ?? "you"}: the archive records who saves each version.`),
      problems,
      h("div", { class: "actions" }, h("button", { type: "submit", class: "primary" }, "Save"), h("button", { type: "button", onclick: () => dialog.close() }, "Cancel")),
    ),
  );
  dialog.addEventListener("close", () => dialog.remove());
  document.body.append(dialog);
  dialog.showModal();
  lockName();
  name.focus();

  async function submit(event) {
    event.preventDefault();
    problems.replaceChildren();
    dialog.querySelectorAll(".field-error").forEach((p) => (p.textContent = ""));
    const body = { name: name.value, description: description.value, tags: parseTags(tags.value), scenario: now.scenario };
    try {
      const saved = asVersion.checked && base ? await api.updateScenario(base.id, body) : await api.createScenario(body);
      dialog.close();
      onPick(picked(saved, now.analysis));
      error.textContent = saved.changed === false ? `Nothing changed: still version ${saved.version}.` : `Saved as “${saved.name}” v${saved.version}.`;
    } catch (e) {
      if (!(e instanceof api.ApiError)) {
        problems.replaceChildren(h("p", {}, `Could not reach the server: ${e.message}`));
        return;
      }
      const unplaced = [];
      for (const err of e.errors) {
        const slot = dialog.querySelector(`[data-field="${CSS.escape(String(err.field).replace(/\[\d+\]$/, ""))}"] .field-error`);
        if (slot) slot.textContent = err.message;
        else unplaced.push(err);
      }
      if (unplaced.length || !e.errors.length) problems.replaceChildren(problemList(e.message, unplaced));
    }
  }
}

const versionCache = new Map();

/**
 * Where a job's scenario came from: a link to the archived version it ran, "scenario
 * deleted" if that is gone, or null for a job that sent its own document.
 */
export function scenarioLink(job) {
  if (!job.scenario_id) return null;
  const key = `${job.scenario_id}/${job.scenario_version}`;
  if (!versionCache.has(key)) versionCache.set(key, api.scenarioVersion(job.scenario_id, job.scenario_version).catch((e) => e));
  const slot = h("span", { class: "hint scenario-link" }, `archive v${job.scenario_version}`);
  versionCache.get(key).then((doc) => {
    if (doc instanceof api.ApiError && doc.status === 404) slot.replaceChildren(`from the archive (v${job.scenario_version}; scenario deleted)`);
    else if (doc instanceof Error) slot.replaceChildren(`from the archive (v${job.scenario_version})`);
    else slot.replaceChildren("from ", h("a", { href: routes.archive(job.scenario_id) }, `${doc.name} v${doc.version}`));
  });
  return slot;
}

/** "Run again": the same archived version if the job ran one (and it still exists), else its document. */
export function runAgainButton(job) {
  const note = h("span", { class: "hint", role: "status" });
  const again = { analysis: job.analysis, label: job.label ? `${job.label} (again)` : undefined };
  const button = h(
    "button",
    session.guard({
      type: "button",
      onclick: async () => {
        note.textContent = "";
        try {
          if (job.scenario_id) {
            try {
              await run({ ...again, scenario_id: job.scenario_id, version: job.scenario_version });
              return;
            } catch (e) {
              if (!(e instanceof api.ApiError) || e.status !== 422) throw e;
            }
          }
          await run({ ...again, scenario: job.scenario });
        } catch (e) {
          note.textContent = `Could not run it again: ${e.message}`;
        }
      },
    }, session.needsRole("editor")),
    "Run again",
  );
  return [button, note];
}
