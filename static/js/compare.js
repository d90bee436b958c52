// Compare several finished jobs: one channel of each overlaid on one plot, their metrics and
// verdicts side by side, and the scenario parameters in which they differ.

import * as api from "./api.js";
import { h, jobTitle, routedView } from "./dom.js";
import { accuracyMetrics, flatten, metricLabel, metricValue, orderedMetrics, verdictBadge, verdictMargin } from "./metrics.js";
import { createPlot, destroyPlots, seriesColour, uPlot, widthOf } from "./plots.js";
import * as routes from "./routes.js";

let channel = "frequency_hz";

/** `#/compare/{id},{id}`: the jobs side by side. */
export const render = routedView(async (container, { ids }, life) => {
  life.add(() => destroyPlots(["compare"]));
  let jobs, channels;
  try {
    [jobs, channels] = await Promise.all([Promise.all(ids.map((id) => api.getJob(id))), api.channels()]);
  } catch (e) {
    if (!life.ended) container.replaceChildren(h("div", { class: "card problems" }, h("p", {}, `Could not load the jobs: ${e.message}`)));
    return;
  }
  const serverDiff = await differingPaths(jobs);
  if (life.ended) return;
  const usable = jobs.filter((j) => j.status === "succeeded" && j.analysis !== "characteristic");
  const select = h(
    "select",
    { id: "compare-channel", onchange: () => ((channel = select.value), drawPlot()) },
    // Time is the x axis, not a channel to overlay.
    ...channels.filter((c) => c.name !== "time_s").map((c) => h("option", { value: c.name, selected: c.name === channel }, c.name)),
  );
  const target = h("div", { class: "plot" });
  const note = h("span", { class: "hint", role: "status" });
  container.replaceChildren(
    h(
      "div",
      { class: "compare" },
      h(
        "section",
        { class: "card" },
        h(
          "div",
          { class: "job-title-row" },
          h("h2", {}, `Compare ${jobs.length} jobs`),
          h("label", { for: "compare-channel" }, "Channel"),
          select,
          note,
        ),
        usable.length < jobs.length ? h("p", { class: "hint" }, "Jobs that have not succeeded, or characteristic jobs, have no trace to overlay and are left out of the plot.") : null,
        target,
      ),
      h("div", { class: jobs.length > 2 ? "compare-tables many" : "compare-tables" }, metricsTable(jobs), parameterTable(jobs, serverDiff)),
    ),
  );

  async function drawPlot() {
    destroyPlots(["compare"]);
    note.textContent = "loading…";
    const width = widthOf(target, 900);
    let traces;
    try {
      traces = await Promise.all(usable.map((j) => api.trace(j.id, { channels: [channel], max_points: Math.round(width * 2) })));
    } catch (e) {
      note.textContent = `Could not load traces: ${e.message}`;
      return;
    }
    if (life.ended) return;
    note.textContent = "drag to zoom, double-click to reset";
    const tables = traces.map((t) => [t.columns.time_s, t.columns[channel]]);
    createPlot(target, {
      name: "compare",
      yLabel: channel,
      series: usable.map((j) => ({ label: jobTitle(j), colour: seriesColour(jobs.indexOf(j)) })),
      data: tables.length ? uPlot.join(tables) : [[], []],
      width,
      height: 300,
    });
  }
  drawPlot();
});

/**
 * The scenario paths in which the other jobs differ from the first, by the server's diff
 * (lists and the feedforward choice are one path each); null if the server cannot say.
 */
async function differingPaths(jobs) {
  try {
    const diffs = await Promise.all(jobs.slice(1).map((j) => api.jobsDiff(jobs[0].id, j.id)));
    return new Set(diffs.flatMap((d) => d.changes.map((c) => c.path)));
  } catch (e) {
    console.warn(`no scenario diff for ${jobs.map(jobTitle).join(", ")}:`, e.message);
    return null;
  }
}

/** The keys of all `maps`, each once, in first-seen order. */
const unionOfKeys = (maps) => [...new Set(maps.flatMap((m) => [...m.keys()]))];

function jobHeader(jobs) {
  return h(
    "tr",
    {},
    h("th", { scope: "col" }, ""),
    ...jobs.map((j, i) => h("th", { scope: "col" }, h("span", { class: "swatch", style: { background: seriesColour(i) } }), h("a", { href: routes.job(j.id) }, jobTitle(j)))),
  );
}

function metricsTable(jobs) {
  const perJob = jobs.map((j) => new Map(orderedMetrics({ ...j.metrics, ...accuracyMetrics(j.accuracy) })));
  const paths = unionOfKeys(perJob);
  const verdictNames = [...new Set(jobs.flatMap((j) => (j.verdicts || []).map((v) => v.name)))];
  return h(
    "section",
    { class: "card" },
    h("h3", {}, "Metrics and verdicts"),
    h(
      "div",
      { class: "table-scroll wide" },
      h(
        "table",
        { class: "compact" },
        h("thead", {}, jobHeader(jobs)),
        h(
          "tbody",
          {},
          ...verdictNames.map((name) =>
            h(
              "tr",
              {},
              h("th", { scope: "row" }, name),
              ...jobs.map((j) => {
                const v = (j.verdicts || []).find((x) => x.name === name);
                return h("td", {}, v ? [verdictBadge(v), " ", verdictMargin(v)] : "–");
              }),
            ),
          ),
          ...paths.map((path) => {
            const values = perJob.map((m) => m.get(path));
            return h("tr", {}, h("th", { scope: "row" }, metricLabel(path)), ...values.map((v) => h("td", { class: "num" }, metricValue(path, v))));
          }),
        ),
      ),
    ),
  );
}

/** `serverDiff`: the scenario paths the server's diff names (null: compare here). */
function parameterTable(jobs, serverDiff) {
  const perJob = jobs.map((j) => new Map(flatten({ analysis: j.analysis, ...j.scenario }).map(([k, v]) => [k, JSON.stringify(v)])));
  const paths = unionOfKeys(perJob);
  const differsHere = (p) => new Set(perJob.map((m) => m.get(p))).size > 1;
  // The feedforward table is one path to the server; the analysis is not in the scenario.
  const named = (p) => p === "analysis" ? differsHere(p) : [...serverDiff].some((s) => p === s || p.startsWith(`${s}.`));
  const differing = paths.filter(serverDiff ? named : differsHere);
  const showAll = h("input", { type: "checkbox", id: "show-all-params" });
  const body = h("tbody");
  const render = () =>
    body.replaceChildren(
      ...(showAll.checked ? paths : differing).map((path) => {
        const differs = differing.includes(path);
        return h(
          "tr",
          { class: differs ? "differs" : "" },
          h("th", { scope: "row" }, h("code", {}, path)),
          ...perJob.map((m) => h("td", { class: "num" }, m.get(path) ?? "–")),
        );
      }),
    );
  showAll.addEventListener("change", render);
  render();
  return h(
    "section",
    { class: "card" },
    h("h3", {}, differing.length ? `Parameters that differ (${differing.length})` : "The scenarios are identical"),
    h("p", { class: "hint" }, showAll, " ", h("label", { for: "show-all-params" }, "show all parameters (differences highlighted)")),
    h("div", { class: "table-scroll wide" }, h("table", { class: "compact params" }, h("thead", {}, jobHeader(jobs)), body)),
  );
}
