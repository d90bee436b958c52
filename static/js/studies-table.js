// A study's member table: sortable by any column (the chosen metric, and each member's step
// and estimated error), filtered by text, status, verdict and the plots' brushes, paged; the
// study's extremes highlighted; members selected for the compare view; each row opens its
// member.

import { h } from "./dom.js";
import { ACCURACY_METRICS, metricLabel, metricValue } from "./metrics.js";
import { formatNumber } from "./plots.js";
import { withUnit } from "./studies-define.js";
import { passedOf, valueOf } from "./studies-plots.js";

const PAGE = 20;

/**
 * The table in `container`. `spec` = {columns (parameter paths), metric, verdicts (names),
 * extremes, onOpen(member), onCompare(jobIds)}; returns `{setMembers(members), setFilter(fn)}`,
 * `fn(member)` the plots' brush (null for none).
 */
export function memberTable(container, spec) {
  const state = { members: [], byIndex: new Map(), sort: { key: "index", descending: false }, text: "", status: "", verdict: "", page: 0, brush: null, selected: new Set() };
  const text = h("input", { type: "search", id: "members-filter", placeholder: "index, status or value", oninput: () => ((state.text = text.value.trim().toLowerCase()), (state.page = 0), draw()) });
  const status = h(
    "select",
    { id: "members-status", onchange: () => ((state.status = status.value), (state.page = 0), draw()) },
    ...["", "queued", "running", "succeeded", "failed", "cancelled"].map((s) => h("option", { value: s }, s || "any status")),
  );
  const verdict = h(
    "select",
    { id: "members-verdict", onchange: () => ((state.verdict = verdict.value), (state.page = 0), draw()) },
    h("option", { value: "" }, "any verdict"),
    ...spec.verdicts.flatMap((v) => [h("option", { value: v }, `${v} passed`), h("option", { value: `!${v}` }, `${v} failed`)]),
  );
  const count = h("span", { class: "hint", id: "members-count", role: "status" });
  const compare = h("button", { type: "button", class: "small", id: "members-compare", disabled: true, onclick: () => spec.onCompare([...state.selected].map((i) => state.byIndex.get(i)?.job_id).filter(Boolean)) }, "Compare selected");
  const head = h("thead");
  const body = h("tbody");
  const prev = h("button", { type: "button", class: "small", onclick: () => ((state.page -= 1), draw()) }, "Previous");
  const next = h("button", { type: "button", class: "small", onclick: () => ((state.page += 1), draw()) }, "Next");
  const pageNote = h("span", { class: "hint" });
  container.replaceChildren(
    h(
      "div",
      { class: "members-tools actions" },
      h("label", { for: "members-filter" }, "Filter"),
      text,
      h("label", { class: "visually-hidden", for: "members-status" }, "Status"),
      status,
      h("label", { class: "visually-hidden", for: "members-verdict" }, "Verdict"),
      verdict,
      compare,
      count,
    ),
    h("div", { class: "table-scroll wide" }, h("table", { class: "compact members" }, head, body)),
    h("div", { class: "actions pager" }, prev, pageNote, next),
  );

  const columns = [
    { key: "index", label: "#", value: (m) => m.index, show: (m) => String(m.index) },
    ...spec.columns.map((path) => ({ key: path, label: withUnit(path), value: (m) => valueOf(m, path), show: (m) => shown(valueOf(m, path)) })),
    { key: "status", label: "status", value: (m) => m.status, show: (m) => h("span", { class: `badge status-${m.status}` }, m.status) },
    ...spec.verdicts.map((v) => ({ key: `${v}_margin`, label: v, value: (m) => valueOf(m, `${v}_margin`), show: (m) => verdictCell(m, v) })),
    { key: spec.metric, label: spec.metric.endsWith("_margin") ? `${spec.metric.replace(/_margin$/, "")} margin` : metricLabel(spec.metric), value: (m) => valueOf(m, spec.metric), show: (m) => (spec.metric.endsWith("_margin") ? shown(valueOf(m, spec.metric)) : metricValue(spec.metric, valueOf(m, spec.metric))) },
    ...ACCURACY_METRICS.map((key) => ({ key, label: metricLabel(key), value: (m) => valueOf(m, key), show: (m) => metricValue(key, valueOf(m, key)) })),
    { key: "trace", label: "trace", value: (m) => (m.job_id ? 1 : 0), show: (m) => (m.job_id ? "kept" : "not kept") },
  ].filter((c, i, all) => all.findIndex((d) => d.key === c.key) === i);

  /** Each extreme's member, for the columns shown: `index → [column key]`. */
  const extremeAt = new Map();
  for (const c of columns) {
    const e = spec.extremes?.[c.key];
    if (!e) continue;
    for (const [end, at] of [["min", e.min], ["max", e.max]]) {
      const list = extremeAt.get(at.member) || [];
      list.push([c.key, end]);
      extremeAt.set(at.member, list);
    }
  }

  head.replaceChildren(
    h(
      "tr",
      {},
      h("th", {}, h("span", { class: "visually-hidden" }, "select")),
      ...columns.map((c) =>
        h(
          "th",
          { scope: "col", dataset: { key: c.key } },
          h("button", { type: "button", class: "link sort", onclick: () => sortBy(c.key) }, c.label),
        ),
      ),
    ),
  );

  function sortBy(key) {
    state.sort = { key, descending: state.sort.key === key ? !state.sort.descending : false };
    state.page = 0;
    draw();
  }

  function visible() {
    const col = columns.find((c) => c.key === state.sort.key) || columns[0];
    const rows = state.members.filter((m) => {
      if (state.status && m.status !== state.status) return false;
      if (state.verdict) {
        const failed = state.verdict.startsWith("!");
        if (passedOf(m, state.verdict.replace(/^!/, "")) !== !failed) return false;
      }
      if (state.brush && !state.brush(m)) return false;
      if (!state.text) return true;
      const hay = [m.index, m.status, ...spec.columns.map((p) => JSON.stringify(valueOf(m, p)))].join(" ").toLowerCase();
      return hay.includes(state.text);
    });
    const dir = state.sort.descending ? -1 : 1;
    return rows.sort((a, b) => {
      const [x, y] = [col.value(a), col.value(b)];
      if (x === y) return a.index - b.index;
      if (x === undefined || x === null) return 1;
      if (y === undefined || y === null) return -1;
      return (x < y ? -1 : 1) * dir;
    });
  }

  function draw() {
    const rows = visible();
    const pages = Math.max(1, Math.ceil(rows.length / PAGE));
    state.page = Math.min(Math.max(0, state.page), pages - 1);
    for (const th of head.querySelectorAll("th[data-key]")) {
      th.setAttribute("aria-sort", th.dataset.key === state.sort.key ? (state.sort.descending ? "descending" : "ascending") : "none");
    }
    body.replaceChildren(
      ...rows.slice(state.page * PAGE, (state.page + 1) * PAGE).map((m) => {
        const extremes = extremeAt.get(m.index) || [];
        const box = h("input", {
          type: "checkbox",
          disabled: !m.job_id,
          checked: state.selected.has(m.index),
          "aria-label": m.job_id ? `select member ${m.index} to compare` : `member ${m.index} has no kept trace to compare`,
          onchange: () => {
            if (box.checked) state.selected.add(m.index);
            else state.selected.delete(m.index);
            updateCompare();
          },
        });
        return h(
          "tr",
          { dataset: { index: m.index }, class: extremes.length ? "extreme" : null },
          h("td", {}, box),
          ...columns.map((c) => {
            const at = extremes.filter(([key]) => key === c.key);
            const cell = c.key === "index" ? h("button", { type: "button", class: "link", onclick: () => spec.onOpen(m), "aria-label": `open member ${m.index}` }, c.show(m)) : c.show(m);
            return h("td", { class: at.length ? `num extreme-${at.map(([, end]) => end).join("-")}` : "num", title: at.length ? `the study's ${at.map(([, end]) => end).join(" and ")}` : null }, cell);
          }),
        );
      }),
    );
    count.textContent = `${rows.length} of ${state.members.length} members`;
    count.dataset.shown = String(rows.length);
    pageNote.textContent = `page ${state.page + 1} of ${pages}`;
    prev.disabled = state.page === 0;
    next.disabled = state.page >= pages - 1;
    updateCompare();
  }

  function updateCompare() {
    const n = [...state.selected].filter((i) => state.byIndex.get(i)?.job_id).length;
    compare.disabled = n < 1;
    compare.textContent = n ? `Compare selected (${n})` : "Compare selected";
  }

  return {
    setMembers(members) {
      state.members = members;
      state.byIndex = new Map(members.map((m) => [m.index, m]));
      draw();
    },
    setFilter(fn) {
      state.brush = fn;
      state.page = 0;
      draw();
    },
  };
}

function shown(v) {
  if (typeof v === "number") return formatNumber(v);
  if (v === undefined || v === null) return "–";
  const text = JSON.stringify(v);
  return text.length > 40 ? `${text.slice(0, 40)}…` : text;
}

function verdictCell(m, name) {
  const v = m.verdicts?.find((x) => x.name === name);
  if (!v) return "–";
  return [h("span", { class: `badge ${v.passed ? "pass" : "fail"}` }, v.passed ? "pass" : "fail"), " ", Number.isFinite(v.worst_margin) ? formatNumber(v.worst_margin) : "–"];
}
