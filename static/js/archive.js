// The team-shared scenario archive (API "Scenario archive", issue 5): the picker and the
// "save to archive" dialog in the editor, the archive view (#/archive, #/archive/{id}) with
// search, versions, diff, run, export and import, and the pieces the job and compare views
// borrow: a link to the archived version a job ran, "run again", and the jobs' diff.

import * as api from "./api.js";
import { errorItems, formatTime, h, jobTitle, nextId } from "./dom.js";
import { track } from "./jobs.js";
import * as routes from "./routes.js";

const PAGE = 20;
const JSON_SHORT = 80;

const archivedSource = (doc) => `archive ${doc.name} v${doc.version}`;
const parseTags = (text) => text.split(",").map((t) => t.trim()).filter(Boolean);
const short = (value) => {
  const text = JSON.stringify(value);
  return text === undefined ? "–" : text.length > JSON_SHORT ? `${text.slice(0, JSON_SHORT)}…` : text;
};

/** What the editor loads for version `doc` of an archived scenario. */
function picked(doc, analysis) {
  return {
    scenario: doc.scenario,
    analysis,
    label: doc.name,
    source: archivedSource(doc),
    archived: { scenario_id: doc.id, version: doc.version },
  };
}

function errorList(error) {
  return h(
    "div",
    {},
    h("p", {}, h("strong", {}, error.message)),
    errorItems(error.errors),
  );
}

/** Submit a job and go to it. */
async function runAndShow(submission) {
  const job = await api.submitJob(submission);
  track(job);
  routes.navigate(routes.job(job.id));
}

/**
 * The editor's archive slot: a picker of archived scenarios and, with `current` (a function
 * returning `{scenario, analysis, archived}` or null if the editor's JSON does not parse), a
 * "Save to archive…" button. `onPick` takes `{scenario, analysis, label, source, archived}`.
 * Where the server has no archive (404), the slot stays hidden.
 */
export async function mountArchivePicker(slot, onPick, current) {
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
    ? h("button", { type: "button", class: "small", id: "save-to-archive", onclick: () => openSaveDialog(current, onPick, error) }, "Save to archive…")
    : null;
  slot.replaceChildren(h("label", { for: "archive" }, "Archived scenario"), select, save, error);
  slot.hidden = false;
}

/** The "save to archive" dialog: a new scenario, or a new version of the one loaded. */
async function openSaveDialog(current, onPick, error) {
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
  const ids = { name: nextId("a"), description: nextId("a"), tags: nextId("a"), author: nextId("a") };
  const field = (key, label, control) => h("div", { class: "field", dataset: { field: key } }, h("label", { for: ids[key] }, label), control, h("p", { class: "field-error", role: "alert" }));
  const name = h("input", { type: "text", id: ids.name, maxlength: "200", value: base?.name || "", required: true });
  const description = h("textarea", { id: ids.description, rows: "3" }, base?.description || "");
  const tags = h("input", { type: "text", id: ids.tags, value: (base?.tags || []).join(", "), placeholder: "comma separated" });
  const author = h("input", { type: "text", id: ids.author, value: localStorage.getItem("csdlab-author") || "", placeholder: "anonymous" });
  const asVersion = h("input", { type: "radio", name: "save-as", id: "save-as-version", checked: Boolean(base), disabled: !base });
  const asNew = h("input", { type: "radio", name: "save-as", id: "save-as-new", checked: !base });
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
        asVersion, " ", h("label", { for: "save-as-version" }, base ? `as version ${base.latest_version + 1} of “${base.name}”` : "as a new version (load an archived scenario first)"),
        h("br"),
        asNew, " ", h("label", { for: "save-as-new" }, "as a new scenario"),
      ),
      field("name", "Name (unique in the archive)", name),
      field("description", "Description", description),
      field("tags", "Tags", tags),
      field("author", "Author", author),
      problems,
      h("div", { class: "actions" }, h("button", { type: "submit", class: "primary" }, "Save"), h("button", { type: "button", onclick: () => dialog.close() }, "Cancel")),
    ),
  );
  dialog.addEventListener("close", () => dialog.remove());
  document.body.append(dialog);
  dialog.showModal();
  name.focus();

  async function submit(event) {
    event.preventDefault();
    problems.replaceChildren();
    dialog.querySelectorAll(".field-error").forEach((p) => (p.textContent = ""));
    const body = { name: name.value, description: description.value, tags: parseTags(tags.value), scenario: now.scenario };
    if (author.value.trim()) body.author = author.value.trim();
    localStorage.setItem("csdlab-author", author.value.trim());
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
      if (unplaced.length || !e.errors.length) problems.replaceChildren(errorList({ message: e.message, errors: unplaced }));
    }
  }
}

/** `#/archive` (the list) or `#/archive/{id}` (one scenario); `onLoad` opens a version in the editor. */
export async function renderArchive(container, id, { onLoad }) {
  if (id) await renderScenario(container, id, { onLoad });
  else renderList(container);
}

const listQuery = { q: "", tag: "" };

function renderList(container) {
  const q = h("input", { type: "search", id: "archive-q", value: listQuery.q, placeholder: "name or description" });
  const tag = h("input", { type: "text", id: "archive-tag", value: listQuery.tag, placeholder: "one tag" });
  const rows = h("tbody");
  const more = h("button", { type: "button", hidden: true }, "More");
  const status = h("p", { class: "hint", role: "status" });
  const problems = h("div", { class: "problems", role: "alert" });
  let cursor = null;

  async function load(append) {
    problems.replaceChildren();
    try {
      const page = await api.listScenarios({ q: listQuery.q, tag: listQuery.tag, limit: PAGE, cursor: append ? cursor : undefined });
      if (!append) rows.replaceChildren();
      rows.append(
        ...page.items.map((s) =>
          h(
            "tr",
            { dataset: { id: s.id } },
            h("th", { scope: "row" }, h("a", { href: routes.archive(s.id) }, s.name)),
            h("td", {}, s.description),
            h("td", {}, s.tags.join(", ")),
            h("td", { class: "num" }, `v${s.latest_version}`),
            h("td", {}, formatTime(s.updated_at)),
            h("td", {}, s.author),
          ),
        ),
      );
      cursor = page.next_cursor;
      more.hidden = !cursor;
      status.textContent = rows.children.length ? `${rows.children.length} scenario${rows.children.length > 1 ? "s" : ""}${cursor ? " so far" : ""}.` : "No scenario matches.";
    } catch (e) {
      problems.replaceChildren(errorList(e));
    }
  }
  more.addEventListener("click", () => load(true));

  const search = (event) => {
    event.preventDefault();
    listQuery.q = q.value.trim();
    listQuery.tag = tag.value.trim();
    load(false);
  };

  const file = h("input", { type: "file", id: "archive-import", accept: ".json,application/json", class: "offscreen" });
  const importStatus = h("div", { role: "status" });
  file.addEventListener("change", async () => {
    const chosen = file.files?.[0];
    file.value = "";
    if (!chosen) return;
    let parsed;
    try {
      parsed = JSON.parse(await chosen.text());
    } catch (e) {
      importStatus.replaceChildren(h("p", { class: "problems" }, `${chosen.name} is not JSON: ${e.message}`));
      return;
    }
    importFile(parsed, undefined);
  });
  async function importFile(parsed, rename) {
    importStatus.replaceChildren(h("p", { class: "hint" }, "Importing…"));
    try {
      const doc = await api.importScenario(parsed, rename);
      routes.navigate(routes.archive(doc.id));
    } catch (e) {
      if (e instanceof api.ApiError && e.status === 409) {
        const renameId = nextId("rename");
        const input = h("input", { type: "text", id: renameId, value: `${parsed?.scenario?.name || "imported"} (imported)` });
        importStatus.replaceChildren(
          h("div", { class: "problems" }, h("p", {}, e.message), h("label", { for: renameId }, "Import as "), input, " ", h("button", { type: "button", onclick: () => importFile(parsed, input.value) }, "Import renamed")),
        );
      } else {
        importStatus.replaceChildren(h("div", { class: "problems" }, errorList(e)));
      }
    }
  }

  container.replaceChildren(
    h(
      "section",
      { class: "card archive" },
      h("div", { class: "job-title-row" }, h("h2", {}, "Scenario archive"), h("label", { for: "archive-import", class: "button" }, "Import a scenario file…"), file),
      importStatus,
      h(
        "form",
        { class: "source-grid", role: "search", onsubmit: search },
        h("div", { class: "field" }, h("label", { for: "archive-q" }, "Search"), q),
        h("div", { class: "field" }, h("label", { for: "archive-tag" }, "Tag"), tag),
        h("div", { class: "submit-area" }, h("button", { type: "submit", class: "primary" }, "Find")),
      ),
      problems,
      h(
        "div",
        { class: "table-scroll wide" },
        h(
          "table",
          { class: "compact", id: "archive-list" },
          h("thead", {}, h("tr", {}, ...["Name", "Description", "Tags", "Latest", "Updated", "Author"].map((c) => h("th", { scope: "col" }, c)))),
          rows,
        ),
      ),
      status,
      more,
    ),
  );
  load(false);
}

async function renderScenario(container, id, { onLoad }) {
  let latest;
  let history;
  try {
    [latest, history] = await Promise.all([api.getScenario(id), api.scenarioVersions(id)]);
  } catch (e) {
    const gone = e instanceof api.ApiError && e.status === 404;
    container.replaceChildren(h("div", { class: "card" }, h("h2", {}, gone ? "Scenario not found" : "Could not load the scenario"), h("p", {}, gone ? "It may have been deleted; jobs that ran it keep their document." : e.message), h("a", { href: routes.archive() }, "Back to the archive")));
    return;
  }
  const problems = h("div", { class: "problems", role: "alert" });
  const diffOut = h("div", { class: "diff", "aria-live": "polite" });
  const versions = history.items;
  const radio = (group, n, checked) => h("input", { type: "radio", name: `diff-${group}`, value: String(n), checked, "aria-label": `diff ${group.toUpperCase()}: version ${n}` });

  const act = (label, f) =>
    h("button", {
      type: "button",
      class: "small",
      onclick: async () => {
        problems.replaceChildren();
        try {
          await f();
        } catch (e) {
          problems.replaceChildren(errorList(e));
        }
      },
    }, label);

  const rows = versions.map((v, i) =>
    h(
      "tr",
      { dataset: { version: String(v.version) } },
      h("th", { scope: "row" }, `v${v.version}`),
      h("td", {}, formatTime(v.created_at)),
      h("td", {}, v.author),
      h("td", {}, v.name, v.description ? h("div", { class: "hint" }, v.description) : null),
      h("td", {}, v.tags.join(", ")),
      h("td", {}, radio("a", v.version, i === Math.min(1, versions.length - 1)), " ", radio("b", v.version, i === 0)),
      h(
        "td",
        {},
        act("Load into editor", async () => onLoad(picked(await api.scenarioVersion(id, v.version)))),
        " ",
        act("Run", () => runAndShow({ scenario_id: id, version: v.version, label: `${v.name} v${v.version}` })),
      ),
    ),
  );

  async function showDiff() {
    const pick = (group) => Number(container.querySelector(`input[name="diff-${group}"]:checked`)?.value);
    const [a, b] = [pick("a"), pick("b")];
    if (!a || !b) return;
    const { changes } = await api.versionDiff(id, a, b);
    diffOut.replaceChildren(
      h("h3", {}, changes.length ? `v${a} → v${b}: ${changes.length} field${changes.length > 1 ? "s" : ""} differ` : `v${a} and v${b} are the same scenario`),
      changes.length
        ? h(
            "div",
            { class: "table-scroll wide" },
            h(
              "table",
              { class: "compact", id: "version-diff" },
              h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Field"), h("th", { scope: "col" }, `v${a}`), h("th", { scope: "col" }, `v${b}`))),
              h("tbody", {}, ...changes.map((c) => h("tr", { class: "differs" }, h("th", { scope: "row" }, h("code", {}, c.path)), h("td", { class: "num", title: JSON.stringify(c.a) }, short(c.a)), h("td", { class: "num", title: JSON.stringify(c.b) }, short(c.b))))),
            ),
          )
        : null,
    );
  }

  container.replaceChildren(
    h(
      "section",
      { class: "card archive" },
      h("p", {}, h("a", { href: routes.archive() }, "← Scenario archive")),
      h("div", { class: "job-title-row" }, h("h2", {}, latest.name), h("span", { class: "badge" }, `v${latest.version}`), h("span", { class: "hint" }, latest.tags.join(", "))),
      latest.description ? h("p", {}, latest.description) : null,
      h(
        "div",
        { class: "actions" },
        h("a", { class: "button", href: api.scenarioExportUrl(id), download: "" }, "Export with history"),
        act("Delete", async () => {
          if (!confirm(`Delete “${latest.name}” and all ${versions.length} versions? Jobs that ran it are kept.`)) return;
          await api.deleteScenario(id);
          routes.navigate(routes.archive());
        }),
      ),
      problems,
      h("h3", {}, `History (${versions.length} version${versions.length > 1 ? "s" : ""})`),
      h(
        "div",
        { class: "table-scroll wide" },
        h(
          "table",
          { class: "compact", id: "version-list" },
          h("thead", {}, h("tr", {}, ...["Version", "Saved", "Author", "Name", "Tags", "Diff A / B", ""].map((c) => h("th", { scope: "col" }, c)))),
          h("tbody", {}, ...rows),
        ),
      ),
      versions.length > 1 ? act("Show the diff of A and B", showDiff) : null,
      diffOut,
    ),
  );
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
    {
      type: "button",
      onclick: async () => {
        note.textContent = "";
        try {
          if (job.scenario_id) {
            try {
              await runAndShow({ ...again, scenario_id: job.scenario_id, version: job.scenario_version });
              return;
            } catch (e) {
              if (!(e instanceof api.ApiError) || e.status !== 422) throw e;
            }
          }
          await runAndShow({ ...again, scenario: job.scenario });
        } catch (e) {
          note.textContent = `Could not run it again: ${e.message}`;
        }
      },
    },
    "Run again",
  );
  return [button, note];
}

/**
 * The scenario paths in which the other jobs differ from the first, by the server's diff
 * (lists and the feedforward choice are one path each); null if the server cannot say.
 */
export async function differingPaths(jobs) {
  try {
    const diffs = await Promise.all(jobs.slice(1).map((j) => api.jobsDiff(jobs[0].id, j.id)));
    return new Set(diffs.flatMap((d) => d.changes.map((c) => c.path)));
  } catch (e) {
    console.warn(`no scenario diff for ${jobs.map(jobTitle).join(", ")}:`, e.message);
    return null;
  }
}
