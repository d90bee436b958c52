// The Studies view: `#/studies` lists the studies and holds the define form
// (studies-define.js); `#/studies/{id}` watches one over SSE (progress, cancel) and reads
// it: the plot that fits its parameters (studies-plots.js), the boundary's brackets in
// words, the member table (studies-table.js), CSV, compare, and re-running a member whose
// trace was not kept.

import * as api from "./api.js";
import { formatTime, h, routedView, titledCard } from "./dom.js";
import { onJobChange, track } from "./jobs.js";
import { formatError, metricLabel, metricUnit } from "./metrics.js";
import { formatNumber } from "./plots.js";
import * as routes from "./routes.js";
import * as session from "./session.js";
import { renderDefineForm, unitOf, withUnit } from "./studies-define.js";
import { heatmapPlot, parallelPlot, passedOf, scatterPlot, valueOf } from "./studies-plots.js";
import { memberTable } from "./studies-table.js";

/** Members fetched per request (the API's largest page). */
const MEMBER_PAGE = 1000;
/** Refetch members at most this often while a study runs, ms. */
const REFRESH_MS = 1000;
/** Members refetched per REFRESH_MS at most: a 10,000-member study (about 15 MB of members)
 * is refetched every 10 s while it runs, not every second; the counts follow every event. */
const REFRESH_MEMBERS = 1000;

/** `#/studies` or `#/studies/{id}?plot=&metric=`. */
export const render = routedView(async (container, params, life) => {
  if (params.id) await renderStudy(container, params, life);
  else await renderList(container, life);
});

async function renderList(container, life) {
  const list = h("tbody");
  const defineSlot = h("div");
  container.replaceChildren(
    h("div", { class: "studies" }, h("section", { class: "card" }, h("h2", {}, "Studies"), h("table", { class: "compact studies-list" }, h("thead", {}, h("tr", {}, ...["name", "status", "members", "owner", "created"].map((t) => h("th", { scope: "col" }, t)))), list)), defineSlot),
  );
  const page = await api.listStudies({ limit: 50 });
  if (life.ended) return;
  list.replaceChildren(
    ...(page.items.length
      ? page.items.map((s) => h("tr", { dataset: { id: s.id } }, h("th", { scope: "row" }, h("a", { href: routes.studies(s.id) }, s.name)), h("td", {}, h("span", { class: `badge status-${s.status}` }, s.status)), h("td", { class: "num" }, s.members_total), h("td", {}, s.owner), h("td", {}, formatTime(s.created_at))))
      : [h("tr", {}, h("td", { colspan: 5, class: "hint" }, "No study yet: define one below."))]),
  );
  await renderDefineForm(defineSlot, life);
}

async function allMembers(id) {
  const out = [];
  let cursor;
  do {
    const page = await api.studyMembers(id, { limit: MEMBER_PAGE, cursor });
    out.push(...page.items);
    cursor = page.next_cursor;
  } while (cursor);
  return out;
}

/** The plots that fit a study with `n` parameters, the first the default. */
const plotsFor = (n) => (n <= 1 ? ["scatter"] : n === 2 ? ["heatmap", "parallel"] : ["parallel", "heatmap", "scatter"]);
const PLOT_NAMES = { scatter: "scatter (one parameter)", heatmap: "heatmap (two parameters)", parallel: "parallel coordinates" };

async function renderStudy(container, params, life) {
  const { id } = params;
  let study = await api.getStudy(id).catch((e) => e);
  if (life.ended) return;
  if (study instanceof Error) {
    container.replaceChildren(h("div", { class: "card" }, h("h2", {}, "Study not found"), h("p", {}, study instanceof api.ApiError && study.status === 404 ? `There is no study ${id}; it may have been deleted.` : `Could not load study ${id}: ${study.message}`)));
    return;
  }
  let members = await allMembers(id);
  if (life.ended) return;

  const definition = study.definition || {};
  const design = definition.design || {};
  const specOf = (path) => (definition.parameters || []).find((p) => p.path === path);
  const isLog = (path) => specOf(path)?.scale === "log" || specOf(path)?.distribution?.kind === "lognormal" || (design.kind === "boundary" && path === design.parameter && design.range?.[1] / design.range?.[0] >= 100);
  // The metrics and verdicts come with the first finished member: until then, none to choose.
  let verdicts = [];
  let metrics = [];
  const choice = { plot: plotsFor(study.columns.length).includes(params.plot) ? params.plot : plotsFor(study.columns.length)[0], metric: params.metric, verdict: params.verdict };
  /** Whether the study now offers other metrics or verdicts than shown (then controls and table are drawn anew). */
  function learnChoices() {
    const nowVerdicts = Object.keys(study.verdicts || {}).length ? Object.keys(study.verdicts) : [design.verdict || "csd_acceptance"];
    const nowMetrics = Object.keys(study.extremes || {});
    if (JSON.stringify([nowVerdicts, nowMetrics]) === JSON.stringify([verdicts, metrics])) return false;
    [verdicts, metrics] = [nowVerdicts, nowMetrics];
    const margin = `${design.verdict || "csd_acceptance"}_margin`;
    if (!metrics.includes(choice.metric)) choice.metric = params.metric && !metrics.length ? params.metric : metrics.includes(margin) ? margin : metrics[0] || margin;
    if (!verdicts.includes(choice.verdict)) choice.verdict = verdicts.includes(design.verdict) ? design.verdict : verdicts[0];
    return true;
  }
  let brushes = {};

  const header = h("section", { class: "card study-head" });
  const controls = h("div", { class: "actions study-controls" });
  const plotTarget = h("div", { class: "study-plot-area", id: "study-plot" });
  const boundaryCard = h("div");
  const memberPanel = h("div", { class: "member-panel", id: "member-panel", tabindex: "-1" });
  const tableSlot = h("div");
  const refused = h("span", { class: "field-error", role: "alert" });
  container.replaceChildren(
    h("div", { class: "study" }, header, h("section", { class: "card" }, h("h3", {}, "Results"), controls, plotTarget), boundaryCard, memberPanel, h("section", { class: "card" }, h("h3", {}, "Members"), tableSlot)),
  );

  /** A verdict margin's unit, as the members' verdicts give it ("" until one has run). */
  const marginUnit = (key) => {
    const name = key.replace(/_margin$/, "");
    for (const m of members) {
      const verdict = (m.verdicts || []).find((v) => v.name === name);
      if (verdict && verdict.margin_unit) return verdict.margin_unit;
    }
    return "";
  };
  const label = (key) =>
    key.endsWith("_margin")
      ? `${key.replace(/_margin$/, "")} worst margin${marginUnit(key) ? ` (${marginUnit(key)})` : ""}`
      : study.columns.includes(key)
        ? withUnit(key)
        : metricLabel(key) + (metricUnit(key) ? ` (${metricUnit(key)})` : "");
  const describe = (m) =>
    [`member ${m.index}`, ...study.columns.map((p) => `${p} = ${shortValue(valueOf(m, p))}`), `${label(choice.metric)} = ${shortValue(valueOf(m, choice.metric))}`, `${choice.verdict}: ${verdictWord(passedOf(m, choice.verdict))}`, m.error ? `run failed: ${m.error}` : null, m.job_id ? "trace kept" : "trace not kept"].filter(Boolean).join(" · ");

  // The choices, kept in the URL without redrawing the view.
  const select = (idName, options, key) => {
    const el = h(
      "select",
      {
        id: idName,
        onchange: () => {
          choice[key] = el.value;
          routes.replaceQuietly(routes.studies(id, choice));
          drawResults();
          table = makeTable();
          table.setMembers(members);
          applyBrush();
        },
      },
      ...options.map(([value, text]) => h("option", { value, selected: value === choice[key] }, text)),
    );
    return el;
  };
  const drawControls = () =>
    controls.replaceChildren(
      h("label", { for: "study-plot-kind" }, "Plot"),
      select("study-plot-kind", plotsFor(study.columns.length).map((p) => [p, PLOT_NAMES[p]]), "plot"),
      h("label", { for: "study-metric" }, "Metric"),
      select("study-metric", metrics.map((m) => [m, label(m)]), "metric"),
      h("label", { for: "study-verdict" }, "Pass/fail by"),
      select("study-verdict", verdicts.map((v) => [v, v]), "verdict"),
      h("a", { class: "button", href: api.studyMembersCsvUrl(id), download: `study-${id}.csv`, id: "study-csv" }, "Download CSV"),
      h("span", { class: "legend-key" }, h("span", { class: "key pass-key" }), "pass", h("span", { class: "key fail-key" }), "fail", h("span", { class: "key unjudged-key" }), "not judged"),
    );

  // Kept across redraws: the header is drawn anew on every progress event.
  const cancelButton = h("button", session.guard({ type: "button", id: "study-cancel", onclick: cancelStudy }, session.needsRole("editor")), "Cancel study");
  const removeButton = h("button", session.guard({ type: "button", class: "danger", id: "study-delete", onclick: deleteStudy }, session.needsRole("editor")), "Delete study");
  function drawHeader() {
    const c = study.counts;
    const done = c.succeeded + c.failed + c.cancelled;
    const running = study.status === "running";
    header.replaceChildren(
      h("div", { class: "job-title-row" }, h("h2", {}, study.name), h("span", { class: `badge status-${study.status}`, id: "study-status" }, study.status), h("span", { class: "hint" }, `${study.members_total} members · ${design.kind || "?"} design · traces kept: ${study.keep_traces} · by ${study.owner} · ${formatTime(study.created_at)}`)),
      h("progress", { max: 1, value: study.progress || 0, "aria-label": "members finished" }),
      h(
        "p",
        { class: "study-counts", id: "study-counts", role: "status" },
        `${done} done of ${study.members_total}: `,
        h("span", { class: "count-succeeded" }, `${c.succeeded} succeeded`),
        ` · ${c.running} running · ${c.queued} queued · `,
        h("span", { class: "count-failed" }, `${c.failed} failed`),
        ` · ${c.cancelled} cancelled`,
      ),
      h("p", { class: "study-verdicts", id: "study-verdicts" }, ...Object.entries(study.verdicts || {}).flatMap(([name, pf]) => [h("span", { class: "verdict-count", dataset: { verdict: name, passed: pf.passed, failed: pf.failed } }, h("strong", {}, name), ` ${pf.passed} passed, ${pf.failed} failed`), " "])),
      leastAccurate(),
      h("div", { class: "actions" }, running ? cancelButton : null, removeButton, refused),
    );
  }

  /** The member with the largest estimated error, from the study's extremes (none before one has run). */
  function leastAccurate() {
    const worst = study.extremes?.["accuracy.estimated_error_hz"]?.max;
    if (!worst) return null;
    const member = members.find((m) => m.index === worst.member);
    return h(
      "p",
      { class: "study-accuracy", id: "study-accuracy", dataset: { member: worst.member, value: worst.value } },
      "Least accurate: ",
      member ? h("button", { type: "button", class: "link", onclick: () => openMember(member) }, `member ${worst.member}`) : `member ${worst.member}`,
      `, estimated error ${formatError(worst.value)}`,
    );
  }

  async function cancelStudy() {
    refused.textContent = "";
    try {
      await api.cancelStudy(id);
      await refresh();
    } catch (e) {
      refused.textContent = `Could not cancel: ${e.message}`;
    }
  }
  async function deleteStudy() {
    if (!confirm(`Delete the study “${study.name}”, its members and their kept traces?`)) return;
    try {
      await api.deleteStudy(id);
      routes.navigate(routes.studies());
    } catch (e) {
      refused.textContent = `Could not delete: ${e.message}`;
    }
  }

  /** The boundary's curve points as the plots draw them. */
  const curve = () =>
    (study.boundary || []).map((p) => ({ across: design.across ? p.across?.[design.across.path] : undefined, pass: p.last_pass, fail: p.first_fail, point: p }));

  function drawResults() {
    const onOpen = openMember;
    const n = study.columns.length;
    const cols = study.columns;
    if (!members.some((m) => m.metrics)) {
      plotTarget.replaceChildren(h("p", { class: "hint" }, "No member has finished yet: results fill in as they do."));
      return;
    }
    if (choice.plot === "scatter" || n === 1) {
      const param = design.kind === "boundary" ? design.parameter : cols[0];
      scatterPlot(plotTarget, { members, param, paramLabel: withUnit(param), metric: choice.metric, metricLabel: label(choice.metric), verdict: choice.verdict, logX: isLog(param), brackets: curve().filter((c) => Number.isFinite(c.pass) && Number.isFinite(c.fail) && c.point.crossing).map((c) => [c.pass, c.fail]), describe, onOpen });
    } else if (choice.plot === "heatmap") {
      const [x, y] = design.kind === "boundary" ? [design.parameter, design.across.path] : cols;
      heatmapPlot(plotTarget, { members, x, y, xLabel: withUnit(x), yLabel: withUnit(y), metric: choice.metric, metricLabel: label(choice.metric), unit: choice.metric.endsWith("_margin") ? marginUnit(choice.metric) || "margin" : metricUnit(choice.metric), verdict: choice.verdict, logX: isLog(x), logY: isLog(y), curve: design.kind === "boundary" ? curve().filter((c) => c.point.crossing) : [], describe, onOpen });
    } else {
      const axes = [...cols.map((p) => ({ path: p, label: withUnit(p), log: isLog(p) })), { path: choice.metric, label: label(choice.metric), log: false }];
      parallelPlot(plotTarget, {
        members,
        axes,
        verdict: choice.verdict,
        brushes,
        onBrush: (next) => {
          brushes = next;
          drawResults();
          applyBrush();
        },
        describe,
        onOpen,
      });
    }
  }

  /** The member table follows the parallel coordinates' brushes. */
  function applyBrush() {
    const active = choice.plot === "parallel" ? Object.entries(brushes) : [];
    table.setFilter(active.length ? (m) => active.every(([path, [lo, hi]]) => Number.isFinite(valueOf(m, path)) && valueOf(m, path) >= lo && valueOf(m, path) <= hi) : null);
    const clear = plotTarget.querySelector(".clear-brushes");
    if (active.length && !clear) plotTarget.append(h("button", { type: "button", class: "small clear-brushes", onclick: () => ((brushes = {}), drawResults(), applyBrush()) }, "Clear brushes"));
  }

  function drawBoundary() {
    if (design.kind !== "boundary") return boundaryCard.replaceChildren();
    const points = study.boundary || [];
    const unit = unitOf(design.parameter);
    boundaryCard.replaceChildren(
      titledCard(
        "Boundary",
        points.length
          ? h(
              "ul",
              { class: "boundary-points" },
              ...points.map((p, i) => {
                const at = curve()[i].across;
                const probes = members
                  .filter((m) => (m.status === "succeeded" || m.status === "failed") && (at === undefined || JSON.stringify(valueOf(m, design.across.path)) === JSON.stringify(at)))
                  .sort((a, b) => valueOf(a, design.parameter) - valueOf(b, design.parameter));
                return h(
                  "li",
                  { class: "boundary-point", dataset: { lastPass: p.last_pass ?? "", firstFail: p.first_fail ?? "", crossing: p.crossing, runs: p.runs } },
                  h("p", { class: "boundary-answer" }, h("strong", {}, boundaryAnswer(p, design, unit, at))),
                  h("p", { class: "hint" }, p.summary, p.monotone === false ? " (not monotone)" : "", p.converged === false ? " (not converged)" : ""),
                  h("p", { class: "probes" }, `Probes (${probes.length}): `, ...probes.map((m) => h("button", { type: "button", class: `small probe ${probeWord(m, design.verdict)}`, onclick: () => openMember(m), title: m.error || describe(m) }, `${formatNumber(valueOf(m, design.parameter))} ${probeWord(m, design.verdict)}`))),
                );
              }),
            )
          : null,
        study.status === "running" ? "Searching: the bracket shows once the search is done." : "No finding.",
      ),
    );
  }

  /** A member: its job view if its trace was kept, else the offer to re-run it with its trace. */
  function openMember(m) {
    if (m.job_id) {
      routes.navigate(routes.job(m.job_id));
      return;
    }
    const note = h("p", { class: "hint", role: "status", id: "rerun-status" });
    const finished = m.status === "succeeded" || m.status === "failed";
    const rerun = h(
      "button",
      session.guard(
        {
          type: "button",
          class: "primary",
          id: "rerun-member",
          disabled: !finished,
          onclick: async () => {
            rerun.disabled = true;
            note.textContent = "Submitting…";
            try {
              const job = await api.rerunMember(id, m.index);
              track(job);
              note.replaceChildren(`Re-running as job ${job.id.slice(0, 8)}: ${job.status}`);
              life.add(
                onJobChange((j) => {
                  if (j.id !== job.id) return;
                  const pct = Number.isFinite(j.progress) ? ` ${Math.round(j.progress * 100)} %` : "";
                  note.replaceChildren(`Re-run job ${job.id.slice(0, 8)}: ${j.status}${j.status === "running" ? pct : ""}. `, h("a", { href: routes.job(job.id) }, "Open its job view"));
                  if (api.isTerminal(j.status)) refresh();
                }),
              );
            } catch (e) {
              note.textContent = `Could not re-run it: ${e.message}`;
              rerun.disabled = false;
            }
          },
        },
        session.needsRole("editor"),
      ),
      "Re-run with its trace",
    );
    memberPanel.replaceChildren(
      h(
        "section",
        { class: "card" },
        h("h3", {}, `Member ${m.index}`),
        h("p", {}, describe(m)),
        h("p", {}, finished ? "Its trace was not kept. Re-running it keeps the trace, as a job of its own." : `It has not finished (${m.status}): there is no trace yet.`),
        h("div", { class: "actions" }, rerun, h("button", { type: "button", onclick: () => memberPanel.replaceChildren() }, "Close")),
        note,
      ),
    );
    memberPanel.focus();
  }

  const makeTable = () => memberTable(tableSlot, { columns: study.columns, metric: choice.metric, verdicts, extremes: study.extremes, onOpen: openMember, onCompare: (ids) => routes.navigate(routes.compare(ids)) });
  let table = null;

  function drawAll() {
    if (learnChoices() || !table) {
      drawControls();
      table = makeTable();
    }
    drawHeader();
    drawResults();
    drawBoundary();
    table.setMembers(members);
    applyBrush();
  }

  let refreshing = null;
  let drawn = JSON.stringify([study, members]);
  async function refresh() {
    refreshing ??= (async () => {
      const [s, m] = await Promise.all([api.getStudy(id), allMembers(id)]);
      // Unchanged answers draw nothing: a redraw would drop the user's hover, focus or drag.
      const now = JSON.stringify([s, m]);
      if (life.ended || now === drawn) return;
      drawn = now;
      study = s;
      members = m;
      drawAll();
    })().finally(() => (refreshing = null));
    return refreshing;
  }

  drawAll();
  // Live: counts on every event; members and results refetched at most once a second (less
  // often for large studies).
  if (study.status === "running") {
    const source = api.studyEvents(id);
    life.add(() => source.close());
    let timer = null;
    const later = () => {
      if (timer) return;
      timer = setTimeout(() => {
        timer = null;
        refresh().catch(() => {});
      }, REFRESH_MS * Math.max(1, Math.ceil((study.members_total || 0) / REFRESH_MEMBERS)));
    };
    life.add(() => clearTimeout(timer));
    source.addEventListener("progress", (e) => {
      Object.assign(study, JSON.parse(e.data));
      drawHeader();
      later();
    });
    source.addEventListener("status", (e) => {
      Object.assign(study, JSON.parse(e.data));
      source.close();
      clearTimeout(timer);
      timer = null;
      refresh().catch(() => {});
    });
    // The stream ends after its status event; a broken one falls back to one refetch.
    source.addEventListener("error", () => {
      if (source.readyState === EventSource.CLOSED) refresh().catch(() => {});
    });
  }
}

const verdictWord = (p) => (p === true ? "pass" : p === false ? "fail" : "not judged");

/** A boundary probe's outcome: a run that failed (say, a drive that cannot start) did not pass. */
const probeWord = (m, verdict) => (m.status === "failed" ? "fail" : verdictWord(passedOf(m, verdict)));

const shortValue = (v) => (typeof v === "number" ? formatNumber(v) : v === undefined || v === null ? "–" : JSON.stringify(v).slice(0, 40));

/** "largest leakage that passes csd_acceptance: 7.3e-12 – 7.4e-12 m³/(s·Pa)". */
function boundaryAnswer(p, design, unit, across) {
  const where = across === undefined ? "" : ` at ${design.across.path} = ${shortValue(across)}`;
  if (!p.crossing) return `No crossing${where}: ${p.summary}`;
  const [pass, fail] = [p.last_pass, p.first_fail];
  const word = pass < fail ? "largest" : "smallest";
  const [a, b] = pass < fail ? [pass, fail] : [fail, pass];
  return `${word} ${design.parameter} that passes ${design.verdict}${where}: ${formatNumber(a)} – ${formatNumber(b)}${unit ? ` ${unit}` : ""}`;
}
