// One job: its state while it runs, then the synchronised plots with bands and markers,
// metrics, the result's accuracy, verdicts and disturbances; zooming refetches the window at higher resolution.

import * as api from "./api.js";
import { runAgainButton, scenarioLink } from "./archive-widgets.js";
import { CHARACTERISTIC_PLOTS, renderCharacteristic } from "./characteristic.js";
import { copyText, formatDuration, formatTime, h, jobTitle, routedView, runSeconds, titledCard } from "./dom.js";
import { openInEditor } from "./editor.js";
import { cancel, onJobChange, remove, track } from "./jobs.js";
import { accuracyCard, metricRows, verdictList } from "./metrics.js";
import { createPlot, cssVar, destroyPlots, formatNumber, registry, widthOf } from "./plots.js";
import { provenanceCard } from "./recordings.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

/** The stacked plots of a transient job, top to bottom. */
const PANELS = [
  { name: "frequency", title: "Generator frequency", yLabel: "frequency (Hz)", channels: ["frequency_hz"], labels: ["frequency (Hz)"], height: 200 },
  { name: "speed", title: "Output and input speed", yLabel: "speed (rpm)", channels: ["output_rpm", "input_rpm"], labels: ["output (rpm)", "CSD input (rpm)"], height: 135 },
  { name: "swashplate", title: "Swash-plate angle", yLabel: "γ (deg)", channels: ["swashplate_deg"], labels: ["swash plate (deg)"], height: 135 },
  { name: "pressure", title: "Loop pressure", yLabel: "p (MPa)", channels: ["pressure_mpa"], labels: ["loop pressure (MPa)"], height: 135 },
  { name: "load", title: "Load", yLabel: "load (kW)", channels: ["load_kw"], labels: ["load (kW)"], height: 135 },
];
const CHANNELS = PANELS.flatMap((p) => p.channels);
/** Every plot this view may draw, for a job of either analysis. */
const PLOTS = [...PANELS.map((p) => p.name), ...Object.values(CHARACTERISTIC_PLOTS)];

/** A job's progress as the waiting card shows it. */
const percent = (job) => `${Math.round((job.progress || 0) * 100)} %`;

/** "Edit as new run": the job's scenario in the editor, labelled as an edit of it. */
const editAsNew = (job) => openInEditor({ scenario: job.scenario, analysis: job.analysis, label: job.label ? `${job.label} (edited)` : "", source: `job ${job.id}` });

/** `#/jobs/{id}`: the job, followed through the job list until it ends. */
export const render = routedView(async (container, { id }, life) => {
  life.add(() => destroyPlots(PLOTS));
  let job = await api.getJob(id).catch((e) => e);
  if (life.ended) return;
  if (job instanceof Error) {
    container.replaceChildren(
      h("div", { class: "card" }, h("h2", {}, "Job not found"), h("p", {}, job instanceof api.ApiError && job.status === 404 ? `There is no job ${id}; it may have been deleted.` : `Could not load job ${id}: ${job.message}`)),
    );
    return;
  }
  track(job);
  const header = h("div", { class: "job-head card" });
  const refused = h("span", { class: "field-error", role: "alert" });
  const body = h("div", { class: "job-body" });
  container.replaceChildren(header, body);

  // The body is redrawn when the status changes or the results arrive, not on progress.
  let shown = null;
  const show = (j) => {
    job = j;
    renderHeader(header, job, refused);
    const key = `${job.status}:${Boolean(job.metrics)}`;
    if (key !== shown) {
      shown = key;
      renderBody(body, job, life);
    } else if (!api.isTerminal(job.status)) {
      const bar = body.querySelector("progress");
      if (bar) bar.value = job.progress || 0;
      const pct = body.querySelector(".pct");
      if (pct) pct.textContent = percent(job);
    }
  };
  show(job);
  life.add(
    onJobChange((j, { deleted }) => {
      if (j.id !== id) return;
      if (deleted) {
        routes.navigate(routes.editor());
        return;
      }
      show({ ...job, ...j });
    }),
  );
});

/** `refused` (kept across redraws) says why the server refused a cancel or delete. */
function renderHeader(header, job, refused) {
  const copied = h("span", { class: "hint", role: "status" });
  const flash = (text) => {
    copied.textContent = text;
    setTimeout(() => (copied.textContent = ""), 2500);
  };
  const succeeded = job.status === "succeeded";
  const transient = job.analysis !== "characteristic";
  const ran = runSeconds(job);
  header.replaceChildren(
    h(
      "div",
      { class: "job-title-row" },
      h("h2", {}, jobTitle(job)),
      h("span", { class: `badge status-${job.status}` }, job.status),
      h("span", { class: "hint" }, `${job.analysis || "transient"} · created ${formatTime(job.created_at)}${job.owner ? ` by ${job.owner}` : ""} · ran ${formatDuration(ran)} · id `, h("code", {}, job.id)),
      scenarioLink(job),
    ),
    h(
      "div",
      { class: "actions" },
      succeeded && transient ? h("a", { class: "button", href: api.traceCsvUrl(job.id), download: `${job.label || job.id}.csv` }, "Download trace CSV") : null,
      h("button", { type: "button", onclick: async () => flash((await copyText(JSON.stringify(job.scenario, null, 2))) ? "Scenario JSON copied." : "Copy failed.") }, "Copy scenario JSON"),
      h("button", { type: "button", onclick: async () => flash((await copyText(location.href)) ? "Link copied." : "Copy failed.") }, "Copy link"),
      h("button", { type: "button", onclick: () => editAsNew(job) }, "Edit as new run"),
      runAgainButton(job),
      api.isTerminal(job.status) ? null : h("button", session.guard({ type: "button", onclick: () => cancel(job.id, refused) }, session.jobReason(job, "cancel")), "Cancel"),
      h("button", session.guard({ type: "button", class: "danger", onclick: () => remove(job.id, refused) }, session.jobReason(job, "delete")), "Delete"),
      copied,
      refused,
    ),
  );
}

function renderBody(body, job, life) {
  destroyPlots(PLOTS);
  if (job.status === "queued" || job.status === "running") {
    body.replaceChildren(
      h(
        "div",
        { class: "card waiting" },
        h("p", {}, job.status === "queued" ? "Waiting for a worker…" : "Simulating…", " ", h("span", { class: "pct" }, percent(job))),
        h("progress", { max: 1, value: job.progress || 0, "aria-label": "job progress" }),
        h("p", { class: "hint" }, "The results appear here when the job finishes."),
      ),
    );
  } else if (job.status === "failed") {
    body.replaceChildren(h("div", { class: "card problems" }, h("h3", {}, "The run failed"), h("p", {}, job.error || "No reason given.")), ...[provenanceCard(job.scenario)].filter(Boolean));
  } else if (job.status === "cancelled") {
    body.replaceChildren(h("div", { class: "card" }, h("p", {}, "This job was cancelled before it finished.")));
  } else if (job.analysis === "characteristic") {
    renderCharacteristic(body, job, life);
  } else {
    renderTransient(body, job, life);
  }
}

/** The generator's reference frequency the bands and the frequency axis are drawn about. */
const nominalHz = (job) => job.scenario?.generator?.frequency_hz || 400;

function decorFor(job, panel) {
  const scenario = job.scenario || {};
  const decor = { hbands: [], hlines: [], xspans: [], xlines: [] };
  for (const [t0, t1] of scenario.controller?.pid_disconnected || []) decor.xspans.push({ from: t0, to: t1, fill: cssVar("--pid-off") });
  for (const d of job.disturbances || []) decor.xlines.push({ x: d.time_s, stroke: cssVar("--disturbance"), dash: [2, 3] });
  for (const verdict of job.verdicts || []) {
    if (!verdict.passed && Number.isFinite(verdict.first_violation_s)) {
      decor.xlines.push({ x: verdict.first_violation_s, stroke: cssVar("--fail"), dash: [6, 3], width: 2 });
    }
  }
  if (panel.name === "frequency") {
    const f = nominalHz(job);
    decor.hbands.push({ from: f * 0.98, to: f * 1.02, fill: cssVar("--band") });
    // The MIL-STD-704F band is 393–407 Hz for 400 Hz systems; sim-core scales its limits with f_ref.
    const mil = (hz) => (hz * f) / 400;
    decor.hlines.push({ y: mil(393), stroke: cssVar("--mil"), dash: [5, 4] }, { y: mil(407), stroke: cssVar("--mil"), dash: [5, 4] }, { y: f, stroke: cssVar("--grid-strong"), dash: [] });
  }
  return decor;
}

function renderTransient(body, job, life) {
  const plotsCol = h("div", { class: "plots", role: "group", "aria-label": "Trace plots" });
  const windowNote = h("span", { class: "hint", role: "status" });
  const duration = job.scenario?.duration_s ?? 0;
  const view = { from: 0, to: duration, seq: 0 };

  const controls = h(
    "div",
    { class: "zoom-controls", role: "toolbar", "aria-label": "Time window" },
    h("button", { type: "button", class: "small", onclick: () => zoomBy(0.5) }, "Zoom in"),
    h("button", { type: "button", class: "small", onclick: () => zoomBy(2) }, "Zoom out"),
    h("button", { type: "button", class: "small", onclick: () => pan(-0.5), "aria-label": "Pan left" }, "◀"),
    h("button", { type: "button", class: "small", onclick: () => pan(0.5), "aria-label": "Pan right" }, "▶"),
    h("button", { type: "button", class: "small", onclick: () => load(0, duration) }, "Full range"),
    windowNote,
    h("span", { class: "hint legend-key" }, h("span", { class: "key band" }), "±2 % band ", h("span", { class: "key mil" }), "393–407 Hz (MIL-STD-704F) ", h("span", { class: "key fail" }), "first violation ", h("span", { class: "key dist" }), "disturbance ", h("span", { class: "key pid" }), "PID cut out"),
  );
  const side = h(
    "aside",
    { class: "results", "aria-label": "Metrics and verdicts" },
    verdictList(job.verdicts || [], (t) => load(Math.max(0, t - 1), Math.min(duration, t + 1))),
    metricRows(job.metrics || {}),
    accuracyCard(job.accuracy),
    disturbanceTable(job.disturbances || []),
    provenanceCard(job.scenario),
  );
  body.replaceChildren(h("div", { class: "transient" }, h("div", { class: "plots-col" }, controls, plotsCol), side));

  const targets = PANELS.map((p) => {
    const el = h("div", { class: "plot" });
    plotsCol.append(el);
    return el;
  });

  function zoomBy(factor) {
    const centre = (view.from + view.to) / 2;
    const half = Math.min(duration / 2, ((view.to - view.from) * factor) / 2);
    const from = Math.max(0, Math.min(centre - half, duration - 2 * half));
    load(from, from + 2 * half);
  }
  function pan(fraction) {
    const span = view.to - view.from;
    const from = Math.max(0, Math.min(duration - span, view.from + fraction * span));
    load(from, from + span);
  }

  async function load(from, to) {
    if (!(to > from)) return;
    const seq = ++view.seq;
    const whole = from <= 0 && to >= duration;
    const width = widthOf(plotsCol, 700);
    windowNote.textContent = "loading…";
    let trace;
    try {
      trace = await api.trace(job.id, {
        channels: CHANNELS,
        from_s: whole ? undefined : from,
        to_s: whole ? undefined : to,
        max_points: Math.round(width * 2),
      });
    } catch (e) {
      windowNote.textContent = `Could not load the trace: ${e.message}`;
      return;
    }
    if (life.ended || seq !== view.seq) return;
    view.from = from;
    view.to = to;
    const time = trace.columns.time_s || [];
    windowNote.textContent = `${formatNumber(from)}–${formatNumber(to)} s · ${time.length} points`;
    PANELS.forEach((panel, i) => {
      const data = [time, ...panel.channels.map((c) => trace.columns[c] || [])];
      const existing = registry[panel.name];
      if (existing) {
        existing.setData(data, false);
        existing.setScale("x", { min: from, max: to });
      } else {
        const f = nominalHz(job);
        createPlot(targets[i], {
          name: panel.name,
          title: panel.title,
          xLabel: i === PANELS.length - 1 ? "t (s)" : null,
          yLabel: panel.yLabel,
          series: panel.labels.map((label) => ({ label })),
          data,
          width,
          height: panel.height,
          syncKey: `job-${job.id}`,
          decor: decorFor(job, panel),
          yRange: panel.name === "frequency" ? (u, min, max) => [Math.min(min, f * 0.975), Math.max(max, f * 1.025)] : undefined,
          onZoom: (a, b) => load(Math.max(0, a), Math.min(duration, b)),
          onReset: () => load(0, duration),
        }).setScale("x", { min: from, max: to });
      }
    });
  }

  load(0, duration);
}

function disturbanceTable(disturbances) {
  if (!disturbances.length) return titledCard("Disturbances", null, "None.");
  return titledCard(
    "Disturbances",
    h(
      "table",
      { class: "compact" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "t (s)"), h("th", { scope: "col" }, "kind"), h("th", { scope: "col" }, "settling"))),
      h(
        "tbody",
        {},
        ...disturbances.map((d) =>
          h(
            "tr",
            {},
            h("td", { class: "num" }, formatNumber(d.time_s)),
            h("td", {}, (d.causes || [d.kind]).filter(Boolean).join(", ").replaceAll("_", " ")),
            h("td", { class: d.settled === false ? "fail num" : "num" }, d.settled === false ? "not settled" : formatDuration(d.settling_time_s)),
          ),
        ),
      ),
    ),
  );
}
