// The team-shared scenario archive (API "Scenario archive", issue 5): the archive view
// (#/archive, #/archive/{id}) with search, versions, diff, run, export and import. Its
// pieces shown in other views are in archive-widgets.js.

import * as api from "./api.js";
import { picked } from "./archive-widgets.js";
import { formatTime, h, nextId, problemList, routedView } from "./dom.js";
import { openInEditor } from "./editor.js";
import { run } from "./jobs.js";
import { provenanceCard } from "./recordings.js";
import * as routes from "./routes.js";
import * as session from "./session.js";
import { openShareDialog, visibilityText } from "./share.js";

const PAGE = 20;
const JSON_SHORT = 80;

const short = (value) => {
  const text = JSON.stringify(value);
  return text === undefined ? "–" : text.length > JSON_SHORT ? `${text.slice(0, JSON_SHORT)}…` : text;
};

/** `#/archive` (the list) or `#/archive/{id}` (one scenario). */
export const render = routedView(async (container, { id }, life) => {
  if (id) await renderScenario(container, id, life);
  else renderList(container);
});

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
            h("td", {}, s.owner ?? s.author, s.visibility === "private" ? h("span", { class: "badge private" }, "private") : null),
          ),
        ),
      );
      cursor = page.next_cursor;
      more.hidden = !cursor;
      status.textContent = rows.children.length ? `${rows.children.length} scenario${rows.children.length > 1 ? "s" : ""}${cursor ? " so far" : ""}.` : "No scenario matches.";
    } catch (e) {
      problems.replaceChildren(problemList(e.message, e.errors));
    }
  }
  more.addEventListener("click", () => load(true));

  const search = (event) => {
    event.preventDefault();
    listQuery.q = q.value.trim();
    listQuery.tag = tag.value.trim();
    load(false);
  };

  const importRefusal = session.needsRole("editor");
  const file = h("input", { type: "file", id: "archive-import", accept: ".json,application/json", class: "offscreen", disabled: Boolean(importRefusal) });
  const importButton = importRefusal
    ? h("button", session.guard({ type: "button" }, importRefusal), "Import a scenario file…")
    : h("label", { for: "archive-import", class: "button" }, "Import a scenario file…");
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
        importStatus.replaceChildren(h("div", { class: "problems" }, problemList(e.message, e.errors)));
      }
    }
  }

  container.replaceChildren(
    h(
      "section",
      { class: "card archive" },
      h("div", { class: "job-title-row" }, h("h2", {}, "Scenario archive"), importButton, file),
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
          h("thead", {}, h("tr", {}, ...["Name", "Description", "Tags", "Latest", "Updated", "Owner"].map((c) => h("th", { scope: "col" }, c)))),
          rows,
        ),
      ),
      status,
      more,
    ),
  );
  load(false);
}

async function renderScenario(container, id, life) {
  let latest;
  let history;
  try {
    [latest, history] = await Promise.all([api.getScenario(id), api.scenarioVersions(id)]);
  } catch (e) {
    if (life.ended) return;
    const gone = e instanceof api.ApiError && e.status === 404;
    container.replaceChildren(h("div", { class: "card" }, h("h2", {}, gone ? "Scenario not found" : "Could not load the scenario"), h("p", {}, gone ? "It may have been deleted; jobs that ran it keep their document." : e.message), h("a", { href: routes.archive() }, "Back to the archive")));
    return;
  }
  if (life.ended) return;
  const problems = h("div", { class: "problems", role: "alert" });
  const accessParts = () => [
    latest.owner ? `Owner ${latest.owner} · ` : "",
    visibilityText(latest),
    latest.my_access ? ` · you may ${latest.my_access === "read" ? "read it" : latest.my_access === "edit" ? "read and edit it" : "manage it"}` : "",
  ];
  const accessLine = h("p", { class: "hint access-line", id: "scenario-access" }, ...accessParts());
  const diffOut = h("div", { class: "diff", "aria-live": "polite" });
  const versionOut = h("div", { class: "version-detail", id: "version-detail", "aria-live": "polite" });
  /** Where version `doc`'s profiles came from (a saved study has no profiles of its own). */
  const showVersion = (doc) => {
    if (!doc.scenario) return;
    versionOut.replaceChildren(
      provenanceCard(doc.scenario, `v${doc.version}: recorded profiles`) ?? h("p", { class: "hint" }, `v${doc.version}: no recorded profile (its profiles are typed breakpoints).`),
    );
  };
  const versions = history.items;
  const radio = (group, n, checked) => h("input", { type: "radio", name: `diff-${group}`, value: String(n), checked, "aria-label": `diff ${group.toUpperCase()}: version ${n}` });

  /** A button doing `f`, whose refusal shows in the problems box; `reason` disables it and says why. */
  const act = (label, f, reason = null) =>
    h("button", session.guard({
      type: "button",
      class: "small",
      onclick: async () => {
        problems.replaceChildren();
        try {
          await f();
        } catch (e) {
          problems.replaceChildren(problemList(e.message, e.errors));
        }
      },
    }, reason), label);
  const runRefusal = session.needsRole("editor");

  const rows = versions.map((v, i) =>
    h(
      "tr",
      { dataset: { version: String(v.version) } },
      h("th", { scope: "row" }, `v${v.version}`),
      h("td", {}, formatTime(v.created_at)),
      h(
        "td",
        {},
        v.author,
        v.original_author || v.original_created_at
          ? h("div", { class: "hint original" }, `imported; originally ${v.original_author || "unknown"}${v.original_created_at ? `, ${formatTime(v.original_created_at)}` : ""}`)
          : null,
      ),
      h("td", {}, v.name, v.description ? h("div", { class: "hint" }, v.description) : null),
      h("td", {}, v.tags.join(", ")),
      h("td", {}, radio("a", v.version, i === Math.min(1, versions.length - 1)), " ", radio("b", v.version, i === 0)),
      h(
        "td",
        {},
        act("Load into editor", async () => openInEditor(picked(await api.scenarioVersion(id, v.version)))),
        " ",
        act("Show", async () => showVersion(await api.scenarioVersion(id, v.version))),
        " ",
        act("Run", () => run({ scenario_id: id, version: v.version, label: `${v.name} v${v.version}` }), runRefusal),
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
      accessLine,
      h(
        "div",
        { class: "actions" },
        h("a", { class: "button", href: api.scenarioExportUrl(id), download: "" }, "Export with history"),
        latest.my_access === "manage"
          ? act("Share…", async () => openShareDialog(latest, (access) => {
              Object.assign(latest, access);
              accessLine.replaceChildren(...accessParts());
            }), session.needsRole("editor"))
          : null,
        act(
          "Delete",
          async () => {
            if (!confirm(`Delete “${latest.name}” and all ${versions.length} versions? Jobs that ran it are kept.`)) return;
            await api.deleteScenario(id);
            routes.navigate(routes.archive());
          },
          session.scenarioReason(latest, "manage"),
        ),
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
      versionOut,
    ),
  );
  showVersion(latest);
}
