// Recorded profiles (issue 18): the editor's "From a recording" panel (paste or pick a CSV,
// its options, a preview of the recording and its decimated line), and where a stored
// profile came from (`engine.n2_source`, `load.power_source`) as the job and archive views
// show it. The server reads and decimates the file; the page only sends its text.

import * as api from "./api.js";
import { h, nextId, problemList, showFieldErrors } from "./dom.js";
import { createPlot, destroyPlots, formatNumber, widthOf } from "./plots.js";

/** The two recordable profiles: the spec's path, where the scenario keeps its provenance, the units. */
export const QUANTITIES = {
  n2: { path: "engine.n2_rpm", sourcePath: "engine.n2_source", units: ["rpm", "%"], profileUnit: "rpm", title: "N2" },
  load: { path: "load.power_kw", sourcePath: "load.power_source", units: ["kW", "W", "kVA"], profileUnit: "kW", title: "load" },
};

/** `engine.n2_rated_rpm`'s default (the CFM56-3's 100 % N2), used when the scenario names none. */
const DEFAULT_RATED_RPM = 14460;

/** The preview plots the panels draw, for their views to destroy. */
export const RECORDING_PLOTS = Object.keys(QUANTITIES).map((q) => `recording-${q}`);

/** A profile given as a recording spec (an object with the file's text) rather than breakpoints. */
export const isRecordingSpec = (value) => Boolean(value) && typeof value === "object" && !Array.isArray(value) && typeof value.csv === "string";

/** Preview answers by the spec they answer, so a card can name its breakpoint count without asking again. */
const previews = new WeakMap();

/** The preview already answered for `spec` (this very object), or undefined. */
export const cachedPreview = (spec) => previews.get(spec);

/** The preview of `spec` (cached by object): `{breakpoints, source, samples}`; an ApiError on a refusal. */
export async function previewOf(quantity, spec, ratedRpm) {
  if (previews.has(spec)) return previews.get(spec);
  const answer = await api.previewRecording({ quantity, recording: spec, ...(quantity === "n2" && spec.unit === "%" ? { n2_rated_rpm: ratedRpm } : {}) });
  previews.set(spec, answer);
  return answer;
}

/** What the user typed into a panel, by profile path, kept while the editor redraws. */
const drafts = new Map();

/** A column as the spec takes it: a 0-based index when all digits, else a header name; blank = the default. */
function columnOf(text) {
  const t = text.trim();
  if (!t) return undefined;
  return /^\d+$/.test(t) ? Number(t) : t;
}

const numberOf = (input) => (input.value.trim() === "" ? undefined : input.valueAsNumber);

/**
 * The "From a recording" panel of a profile card. `quantity` is "n2" or "load";
 * `initial` the spec the profile holds (its options fill the panel), or null;
 * `ratedRpm` the scenario's `engine.n2_rated_rpm`; `onUse({spec, ratedRpm, preview})` puts a
 * previewed spec into the scenario.
 */
export function recordingPanel({ quantity, initial, ratedRpm, onUse }) {
  const q = QUANTITIES[quantity];
  const draft = initial ? { ...initial, rated_rpm: ratedRpm } : drafts.get(q.path) || {};
  const ids = {};
  const id = (key) => (ids[key] ??= nextId(`rec-${quantity}-${key}`));
  const field = (key, label, control) => h("div", { class: "field", dataset: { field: `recording.${key}` } }, h("label", { for: id(key) }, label), control, h("p", { class: "field-error", role: "alert" }));
  const text = (key, placeholder) => h("input", { type: "text", id: id(key), class: `rec-${key}`, autocomplete: "off", placeholder, value: draft[key] === undefined ? "" : String(draft[key]) });
  const number = (key, placeholder, value = draft[key]) =>
    h("input", { type: "number", step: "any", inputmode: "decimal", id: id(key), class: `rec-${key}`, placeholder, value: value === undefined || value === null ? "" : String(value) });
  const choice = (key, options, chosen) => h("select", { id: id(key), class: `rec-${key}` }, ...options.map(([value, label]) => h("option", { value, selected: value === chosen }, label)));

  const csv = h("textarea", { id: id("csv"), class: "rec-csv", rows: "5", spellcheck: "false", placeholder: "time,N2\n0,58.1\n0.0625,58.2\n…" }, draft.csv || "");
  const file = h("input", { type: "file", id: id("file"), class: "rec-file", accept: ".csv,.txt,text/csv,text/plain" });
  const name = text("name", "the file's name");
  const timeColumn = text("time_column", "0 (the first)");
  const valueColumn = text("value_column", "1 (the second)");
  const timeUnit = choice("time_unit", [["s", "s"], ["ms", "ms"], ["iso8601", "ISO-8601 timestamps"]], draft.time_unit || "s");
  const unit = choice("unit", q.units.map((u) => [u, u]), draft.unit || q.units[0]);
  const rated = number("rated_rpm", String(DEFAULT_RATED_RPM), draft.rated_rpm ?? ratedRpm ?? DEFAULT_RATED_RPM);
  const powerFactor = number("power_factor", "e.g. 0.9");
  const windowFrom = number("window_from", "start", draft.window_s?.[0]);
  const windowTo = number("window_to", "end", draft.window_s?.[1]);
  const tolerance = number("tolerance", "default for the unit");
  const ramp = number("ramp_s", "none: a jump is a problem");
  const maxGap = number("max_gap_s", "10");

  const ratedField = field("rated_rpm", "100 % N2 (rpm, engine.n2_rated_rpm)", rated);
  const powerFactorField = field("power_factor", "Power factor (kW = kVA × it)", powerFactor);
  const previewButton = h("button", { type: "button", class: "small rec-preview" }, "Preview");
  const useButton = h("button", { type: "button", class: "small primary rec-use", disabled: true }, "Use this recording");
  const status = h("p", { class: "hint rec-status", role: "status" });
  const summary = h("p", { class: "rec-summary" });
  const problems = h("div", { class: "problems rec-problems", role: "alert", "aria-live": "assertive" });
  const plotTarget = h("div", { class: "rec-plot" });
  const plotName = `recording-${quantity}`;

  const element = h(
    "details",
    // Open while a draft is being worked on; a profile that holds a recording shows it on the card.
    { class: "recording", open: !initial && Boolean(draft.csv) },
    h("summary", {}, "From a recording"),
    h(
      "div",
      { class: "recording-grid" },
      h(
        "div",
        { class: "recording-form" },
        h("div", { class: "field", dataset: { field: "recording.csv" } }, h("label", { for: id("csv") }, "CSV text (paste it, or pick a file)"), csv, h("p", { class: "field-error", role: "alert" })),
        h(
          "div",
          { class: "rec-options" },
          h("div", { class: "field" }, h("label", { for: id("file") }, "File"), file),
          field("name", "Name", name),
          field("time_column", "Time column (name or index)", timeColumn),
          field("value_column", "Value column (name or index)", valueColumn),
          field("time_unit", "Time unit", timeUnit),
          field("unit", `${q.title} unit`, unit),
          quantity === "n2" ? ratedField : powerFactorField,
          h("div", { class: "field", dataset: { field: "recording.window_s" } }, h("label", { for: id("window_from") }, "Window from / to (s)"), h("div", { class: "rec-pair" }, windowFrom, windowTo), h("p", { class: "field-error", role: "alert" })),
          field("tolerance", "Tolerance (recording's unit)", tolerance),
          quantity === "n2" ? field("ramp_s", "Ramp a jump over (s)", ramp) : null,
          field("max_gap_s", "Longest gap between rows (s)", maxGap),
        ),
        h("div", { class: "actions" }, previewButton, useButton, status),
      ),
      h("div", { class: "recording-result" }, summary, plotTarget, problems),
    ),
  );

  const showUnitOptions = () => {
    ratedField.hidden = unit.value !== "%";
    powerFactorField.hidden = unit.value !== "kVA";
  };
  showUnitOptions();

  /** The spec as the panel's fields give it (blank options left to the server's defaults). */
  function spec() {
    const out = { csv: csv.value };
    const optional = {
      name: name.value.trim() || undefined,
      time_column: columnOf(timeColumn.value),
      value_column: columnOf(valueColumn.value),
      time_unit: timeUnit.value,
      unit: unit.value,
      power_factor: unit.value === "kVA" ? numberOf(powerFactor) : undefined,
      tolerance: numberOf(tolerance),
      ramp_s: quantity === "n2" ? numberOf(ramp) : undefined,
      max_gap_s: numberOf(maxGap),
    };
    const [from, to] = [numberOf(windowFrom), numberOf(windowTo)];
    if (from !== undefined && to !== undefined) optional.window_s = [from, to];
    for (const [key, value] of Object.entries(optional)) if (value !== undefined) out[key] = value;
    return out;
  }
  const ratedValue = () => numberOf(rated) ?? DEFAULT_RATED_RPM;

  // What was previewed; any change after it wants a new preview before it can be used.
  let previewed = null;
  function changed() {
    drafts.set(q.path, { ...spec(), window_s: [numberOf(windowFrom), numberOf(windowTo)], rated_rpm: numberOf(rated) });
    showUnitOptions();
    if (previewed) {
      previewed = null;
      useButton.disabled = true;
      status.textContent = "Changed since the preview: preview again to use it.";
    }
  }
  element.addEventListener("input", changed);
  element.addEventListener("change", changed);

  file.addEventListener("change", () => {
    const chosen = file.files?.[0];
    if (!chosen) return;
    const reader = new FileReader();
    reader.onload = () => {
      csv.value = String(reader.result);
      name.value = chosen.name;
      changed();
      status.textContent = `Read ${chosen.name} (${formatBytes(chosen.size)}).`;
    };
    reader.onerror = () => {
      status.textContent = `Could not read ${chosen.name}: ${reader.error?.message || "unknown error"}.`;
    };
    reader.readAsText(chosen);
  });

  function clearResult() {
    destroyPlots([plotName]);
    plotTarget.replaceChildren();
    summary.replaceChildren();
    problems.replaceChildren();
    element.querySelectorAll(".field-error").forEach((p) => (p.textContent = ""));
    element.querySelectorAll("[aria-invalid]").forEach((el) => el.removeAttribute("aria-invalid"));
    element.querySelectorAll(".invalid").forEach((el) => el.classList.remove("invalid"));
  }

  previewButton.addEventListener("click", async () => {
    clearResult();
    previewed = null;
    useButton.disabled = true;
    if (!csv.value.trim()) {
      problems.replaceChildren(problemList("Paste a recording or pick a file first.", []));
      return;
    }
    if ((numberOf(windowFrom) === undefined) !== (numberOf(windowTo) === undefined)) {
      showFieldErrors(element, [{ field: "recording.window_s", message: "give both ends of the window, or neither (the whole file)" }]);
      return;
    }
    const asked = spec();
    const ratedRpm = ratedValue();
    previewButton.disabled = true;
    status.textContent = "Reading the recording…";
    try {
      const answer = await previewOf(quantity, asked, ratedRpm);
      previewed = { spec: asked, ratedRpm, preview: answer };
      status.textContent = "";
      summary.replaceChildren(previewSummary(answer));
      drawPreview(plotTarget, plotName, answer, q.profileUnit);
      useButton.disabled = false;
    } catch (e) {
      status.textContent = "";
      showRefusal(e);
    } finally {
      previewButton.disabled = false;
    }
  });

  /** A 422's problems: the file's (each naming its row and column) listed, an option's beside it. */
  function showRefusal(e) {
    if (!(e instanceof api.ApiError)) {
      problems.replaceChildren(problemList(`Could not reach the server: ${e.message}`, []));
      return;
    }
    const inFile = e.errors.filter((x) => x.field === "recording.csv");
    const unplaced = showFieldErrors(element, e.errors.filter((x) => x.field !== "recording.csv"));
    const listed = [...inFile.map((x) => ({ message: x.message })), ...unplaced];
    const title = inFile.length ? `The recording was refused: ${inFile.length} problem${inFile.length > 1 ? "s" : ""} in the file.` : e.status === 422 ? "The recording was refused." : `${e.title}: ${e.message}`;
    if (listed.length || !e.errors.length) {
      problems.replaceChildren(problemList(title, listed));
      problems.scrollIntoView({ block: "nearest" });
    }
  }

  useButton.addEventListener("click", () => {
    if (previewed) onUse(previewed);
  });

  return { element };
}

/** "N breakpoints from R rows · worst deviation D unit (tolerance T)". */
function previewSummary({ breakpoints, source }) {
  return h(
    "span",
    {},
    h("strong", { class: "rec-count" }, `${breakpoints.length} breakpoints`),
    ` from ${source.rows} rows · worst deviation `,
    h("strong", { class: "rec-deviation" }, `${formatNumber(source.max_deviation)} ${source.unit}`),
    Number.isFinite(source.tolerance) ? ` (tolerance ${formatNumber(source.tolerance)} ${source.unit})` : "",
  );
}

/** The recording (`samples`) and its decimated line (`breakpoints`) on one plot, on one sorted time axis. */
function drawPreview(target, name, { samples, breakpoints }, profileUnit) {
  const rows = [...samples.map(([t, v]) => [t, v, null]), ...breakpoints.map(([t, v]) => [t, null, v])];
  rows.sort((a, b) => a[0] - b[0]);
  createPlot(target, {
    name,
    series: [{ label: "recording", width: 1 }, { label: "breakpoints", width: 1.5, dash: [6, 3] }],
    yLabel: profileUnit,
    data: [rows.map((r) => r[0]), rows.map((r) => r[1]), rows.map((r) => r[2])],
    width: widthOf(target, 420),
    height: 190,
  });
}

function formatBytes(n) {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} kB`;
  return `${(n / 1024 / 1024).toFixed(1)} MB`;
}

/** A SHA-256 in its short form (the full one on hover). */
const shortHash = (hex) => h("code", { title: hex }, String(hex || "").slice(0, 12));

/** A column as the file names it: its header in quotes, or its 0-based index. */
const column = (c) => (typeof c === "number" ? `index ${c}` : `“${c}”`);
const TIME_UNITS = { s: "s", ms: "ms", iso8601: "ISO-8601 timestamps" };

/** Where one profile came from, as a two-column table. */
export function provenanceTable(source) {
  const rows = [
    ["file", source.file ?? "(pasted)"],
    ["time column", `${column(source.time_column)}, in ${TIME_UNITS[source.time_unit] ?? source.time_unit}`],
    ["value column", column(source.value_column)],
    ["unit", [source.unit, source.rated_rpm != null ? ` (100 % = ${formatNumber(source.rated_rpm)} rpm)` : "", source.power_factor != null ? ` (power factor ${formatNumber(source.power_factor)})` : ""].join("")],
    ["window", Array.isArray(source.window_s) ? `${formatNumber(source.window_s[0])}–${formatNumber(source.window_s[1])} s` : "whole file"],
    ["tolerance", `${formatNumber(source.tolerance)} ${source.unit}`],
    ["ramp", source.ramp_s != null ? `${formatNumber(source.ramp_s)} s` : "none"],
    ["rows", String(source.rows)],
    ["SHA-256", shortHash(source.sha256)],
    ["breakpoints", String(source.breakpoints)],
    ["worst deviation", `${formatNumber(source.max_deviation)} ${source.unit}`],
  ];
  return h("table", { class: "compact provenance" }, h("tbody", {}, ...rows.map(([k, v]) => h("tr", { dataset: { key: k } }, h("th", { scope: "row" }, k), h("td", {}, v)))));
}

/** The recorded profiles of a resolved scenario: `[{quantity, title, source}]` (empty when none). */
export function recordedProfiles(scenario) {
  return Object.entries(QUANTITIES)
    .map(([quantity, q]) => ({ quantity, title: q.title, source: q.sourcePath.split(".").reduce((o, k) => o?.[k], scenario) }))
    .filter((p) => p.source && typeof p.source === "object");
}

/** A card of where a scenario's profiles came from, or null when none was recorded. */
export function provenanceCard(scenario, heading = "Recorded profiles") {
  const recorded = recordedProfiles(scenario);
  if (!recorded.length) return null;
  return h(
    "section",
    { class: "card provenance-card" },
    h("h3", {}, heading),
    ...recorded.map(({ quantity, title, source }) => h("div", { class: "provenance-item", dataset: { quantity } }, h("h4", {}, `${title} profile`), provenanceTable(source))),
  );
}

/** One line naming a profile's recording: "from recording NAME (sha 1a2b…): N breakpoints, worst deviation D". */
export function provenanceLine(source) {
  return h(
    "span",
    { class: "provenance-line" },
    `from recording ${source.file ?? "(pasted)"} (`,
    shortHash(source.sha256),
    `, ${source.rows} rows): ${source.breakpoints} breakpoints, worst deviation ${formatNumber(source.max_deviation)} ${source.unit}`,
  );
}
