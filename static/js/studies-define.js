// The form that defines a study (API.md "Studies"): a base scenario (preset, archived
// scenario or the editor's), parameters from the base's numeric fields or alternative
// profiles from the archive, a design, and what traces to keep. The member count (and a
// boundary search's expected runs) shows before submitting; the API's errors appear beside
// the fields they name, member paths (`members[3].controller.pid.kp`) beside their parameter.

import * as api from "./api.js";
import { mountArchivePicker } from "./archive-widgets.js";
import { clearFieldErrors, h, nextId, problemList, showFieldErrors } from "./dom.js";
import { editorScenario } from "./editor.js";
import { formatNumber } from "./plots.js";
import { QUANTITIES, isRecordingSpec } from "./recordings.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

/** Units of scenario fields whose names do not carry them (sim-core scenario.rs). */
const NAMED_UNITS = {
  "hydraulics.leakage_coefficient": "m³/(s·Pa)",
  "hydraulics.relief_coefficient": "m³/(s·Pa)",
  "controller.pid.kp": "m/Hz",
  "controller.pid.ki": "m/(Hz·s)",
  "controller.pid.kd": "m·s/Hz",
};
/** Units by the suffix of a field's name, longest first. */
const SUFFIX_UNITS = [
  ["_m_s", "m/s"],
  ["_kgm2", "kg·m²"],
  ["_nms", "N·m·s/rad"],
  ["_m2", "m²"],
  ["_m3", "m³"],
  ["_pa", "Pa"],
  ["_hz", "Hz"],
  ["_deg", "°"],
  ["_rpm", "rpm"],
  ["_kw", "kW"],
  ["_nm", "N·m"],
  ["_m", "m"],
  ["_s", "s"],
];

/** The unit of a scenario path, "" for a ratio or a count. */
export function unitOf(path) {
  const field = path.replace(/\[\d+\]$/, "");
  if (NAMED_UNITS[field]) return NAMED_UNITS[field];
  return SUFFIX_UNITS.find(([suffix]) => field.endsWith(suffix))?.[1] ?? "";
}

/** `path (unit)`, for axis labels and headers. */
export const withUnit = (path) => (unitOf(path) ? `${path} (${unitOf(path)})` : path);

const isProfile = (v) => Array.isArray(v) && v.length > 0 && v.every((p) => Array.isArray(p) && p.length === 2 && p.every(Number.isFinite));

/** Where recorded profiles came from: a record, not a parameter to vary. */
const SOURCE_PATHS = new Set(Object.values(QUANTITIES).map((q) => q.sourcePath));

/**
 * The scenario's numeric fields `[{path, value}]` and its profiles `[{path, value}]`. A
 * recording spec's options and a profile's provenance are not model parameters, and are left out.
 */
function fieldsOf(scenario, prefix = "", out = { numbers: [], profiles: [] }) {
  for (const [key, value] of Object.entries(scenario || {})) {
    const path = prefix ? `${prefix}.${key}` : key;
    if (SOURCE_PATHS.has(path) || isRecordingSpec(value)) continue;
    if (typeof value === "number") out.numbers.push({ path, value });
    else if (isProfile(value)) out.profiles.push({ path, value });
    else if (value && typeof value === "object" && !Array.isArray(value)) fieldsOf(value, path, out);
  }
  return out;
}

const get = (obj, path) => path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);

/** Numbers typed as "2e-12, 4e-12" (commas or spaces); what is not a number is sent as typed, for the API to name. */
function parseList(text) {
  return text
    .split(/[,\s]+/)
    .filter(Boolean)
    .map((t) => (Number.isFinite(Number(t)) ? Number(t) : t));
}

const num = (input) => (input.value.trim() === "" ? undefined : Number(input.value));

/** A labelled control with its error slot; `field` is the API path it answers for. */
function field(path, label, control, hint) {
  const errId = nextId("err");
  control.setAttribute("aria-describedby", errId);
  return h("div", { class: "field", dataset: { field: path } }, h("label", { for: control.id }, label), control, hint ? h("span", { class: "hint" }, hint) : null, h("p", { class: "field-error", id: errId, role: "alert" }));
}

const input = (attrs) => h("input", { id: nextId("s"), autocomplete: "off", ...attrs });
const select = (attrs, options, chosen) => h("select", { id: nextId("s"), ...attrs }, ...options.map(([value, text]) => h("option", { value, selected: value === chosen }, text)));

/**
 * Expected boundary runs per curve, `[fewest, most]`: a first round over the range, then
 * rounds of `probes` that each narrow the bracket by probes + 1 until it is within the
 * tolerance (a relative one is judged at the bracket's end: between the range's ends).
 */
export function boundaryRuns(low, high, probes, tolerance) {
  const first = Math.max(probes, 2);
  const rounds = (tol) => (tol > 0 ? Math.max(0, Math.ceil(Math.log((high - low) / (first - 1) / tol) / Math.log(probes + 1))) : Infinity);
  if (tolerance.absolute !== undefined) {
    const n = first + probes * rounds(tolerance.absolute);
    return [n, n];
  }
  const ends = [Math.abs(low), Math.abs(high)];
  return [first + probes * rounds(tolerance.relative * Math.max(...ends)), first + probes * rounds(tolerance.relative * Math.min(...ends))];
}

/** The define form in `container`; a created study opens in its own view. */
export async function renderDefineForm(container, life) {
  const presets = await api.presets();
  const verdicts = await api.verdicts();
  if (life.ended) return;
  const submitRefusal = session.needsRole("editor");
  /** The base as chosen: `{spec, scenario}`, the spec as sent and the full scenario it reads. */
  let base = null;

  const name = input({ type: "text", id: "study-name", value: "study" });
  const baseKind = select({ id: "study-base-kind" }, [["preset", "a preset"], ["archive", "an archived scenario"], ["editor", "the scenario in the editor"]], "preset");
  const presetSelect = select({ id: "study-preset" }, presets.map((p) => [p.name, p.name]), presets.find((p) => p.name === "test-stand") ? "test-stand" : presets[0]?.name);
  const presetField = field("base.preset", "Preset", presetSelect);
  const archiveSlot = h("div", { class: "field archive-slot", dataset: { field: "base.scenario_id" } });
  const editorNote = h("p", { class: "hint", id: "study-editor-note" });
  const baseNote = h("p", { class: "hint", id: "study-base-note" });
  const duration = input({ type: "number", step: "any", id: "study-duration", placeholder: "as the base" });
  const durationField = field("base.scenario.duration_s", "Duration (s), optional: shortens every member", duration);

  const paramRows = h("div", { class: "study-params" });
  const addParam = h("button", { type: "button", class: "small", id: "study-add-param", onclick: () => addParameter() }, "Add parameter");
  const paramsSet = h("fieldset", { class: "card", dataset: { field: "parameters" } }, h("legend", {}, "Parameters"), paramRows, addParam, h("p", { class: "field-error", role: "alert" }));

  const designKind = select({ id: "study-design" }, [["grid", "grid (every combination)"], ["random", "random"], ["lhs", "Latin hypercube"], ["sobol", "Sobol sequence"], ["boundary", "boundary search"]], "grid");
  const samples = input({ type: "number", id: "study-samples", value: "16", min: "1", step: "1" });
  const seed = input({ type: "number", id: "study-seed", value: "1", min: "0", step: "1" });
  const sampled = h("div", { class: "study-inline" }, field("design.samples", "Samples", samples), field("design.seed", "Seed", seed));
  const bParam = select({ id: "study-boundary-parameter" }, []);
  const bLow = input({ type: "number", step: "any", id: "study-boundary-low" });
  const bHigh = input({ type: "number", step: "any", id: "study-boundary-high" });
  const bVerdict = select({ id: "study-boundary-verdict" }, verdicts.map((v) => [v.name, v.name]), "csd_acceptance");
  const bTolKind = select({ id: "study-tolerance-kind" }, [["relative", "relative"], ["absolute", "absolute (parameter's unit)"]], "relative");
  const bTol = input({ type: "number", step: "any", id: "study-tolerance", value: "0.02" });
  const bProbes = input({ type: "number", id: "study-probes", value: "2", min: "1", step: "1" });
  const bAcross = select({ id: "study-across" }, []);
  const bAcrossValues = input({ type: "text", id: "study-across-values", placeholder: "e.g. 1e-6, 2e-6, 4e-6" });
  const boundary = h(
    "div",
    { class: "study-inline wrap" },
    field("design.parameter", "Parameter", bParam),
    field("design.range", "From", bLow),
    field("design.range", "to", bHigh),
    field("design.verdict", "Verdict", bVerdict),
    field("design.tolerance", "Tolerance", bTolKind),
    field("design.tolerance", "of", bTol),
    field("design.probes", "Probes per round", bProbes),
    field("design.across.path", "Across (optional)", bAcross),
    field("design.across.values", "its values", bAcrossValues),
  );
  const keep = select({ id: "study-keep" }, [["failed", "of failed members"], ["all", "of every member"], ["none", "of none"]], "failed");
  const count = h("p", { class: "study-count", id: "study-count", role: "status", "aria-live": "polite" });
  const problems = h("div", { class: "problems", role: "alert" });
  const submitButton = h("button", session.guard({ type: "submit", class: "primary", id: "study-submit" }, submitRefusal), "Run study");
  const submitStatus = h("span", { class: "submit-status", role: "status" }, submitRefusal ? `Running a study ${submitRefusal}.` : "");

  const form = h(
    "form",
    { class: "study-define", id: "study-define", novalidate: true, "aria-labelledby": "study-define-title", onsubmit: submit, oninput: update, onchange: update },
    h("h2", { id: "study-define-title" }, "New study"),
    h(
      "fieldset",
      { class: "card", dataset: { field: "base" } },
      h("legend", {}, "Base scenario"),
      h("div", { class: "study-inline wrap" }, field("name", "Name", name), field("base", "Start from", baseKind), presetField, archiveSlot, durationField),
      editorNote,
      baseNote,
      h("p", { class: "field-error", role: "alert" }),
    ),
    paramsSet,
    h("fieldset", { class: "card", dataset: { field: "design" } }, h("legend", {}, "Design"), field("design.kind", "Design", designKind), sampled, boundary, h("p", { class: "field-error", role: "alert" })),
    h("div", { class: "card study-submit" }, field("keep_traces", "Keep traces", keep), count, submitButton, submitStatus),
    problems,
  );
  container.replaceChildren(form);

  // The archived scenarios, for a base and for alternative profiles.
  let archived = [];
  try {
    archived = (await api.listScenarios({ limit: 100 })).items || [];
  } catch {
    archived = [];
  }
  if (life.ended) return;
  await mountArchivePicker(archiveSlot, (picked) => {
    base = { spec: { scenario_id: picked.archived.scenario_id, version: picked.archived.version }, scenario: picked.scenario, source: picked.source };
    refreshFields();
  });

  baseKind.addEventListener("change", chooseBase);
  presetSelect.addEventListener("change", chooseBase);
  function chooseBase() {
    presetField.hidden = baseKind.value !== "preset";
    archiveSlot.hidden = baseKind.value !== "archive";
    editorNote.hidden = baseKind.value !== "editor";
    if (baseKind.value === "preset") {
      const preset = presets.find((p) => p.name === presetSelect.value);
      base = preset ? { spec: { preset: preset.name }, scenario: preset.scenario, source: `preset ${preset.name}` } : null;
    } else if (baseKind.value === "editor") {
      const held = editorScenario();
      base = held ? { spec: { scenario: held.scenario }, scenario: held.scenario, source: held.source || "the editor" } : null;
      editorNote.textContent = held ? `The editor holds ${held.source || "an edited scenario"}.` : "The editor holds no scenario yet: open New run first.";
    } else {
      base = null;
    }
    refreshFields();
  }

  /** Every path select offers the base's numeric fields with unit and current value. */
  let fields = { numbers: [], profiles: [] };
  function refreshFields() {
    fields = fieldsOf(base?.scenario);
    baseNote.textContent = base ? `From ${base.source}: ${fields.numbers.length} numeric fields, ${fields.profiles.length} profiles.` : "Choose a base scenario.";
    for (const row of rows) row.refresh();
    fillPathSelect(bParam, fields.numbers, bParam.value || "hydraulics.leakage_coefficient");
    fillPathSelect(bAcross, fields.numbers, bAcross.value, true);
    update();
  }

  function fillPathSelect(sel, list, chosen, optional = false) {
    const options = list.map(({ path, value }) => h("option", { value: path, selected: path === chosen }, `${path}${unitOf(path) ? ` (${unitOf(path)})` : ""} — now ${formatNumber(value)}`));
    sel.replaceChildren(...(optional ? [h("option", { value: "" }, "— none —")] : []), ...options);
    if (chosen && list.some((f) => f.path === chosen)) sel.value = chosen;
  }

  /** One parameter row: its path and how its values are given. */
  const rows = [];
  function addParameter(path) {
    const row = {};
    const pathSelect = select({ class: "param-path" }, []);
    const mode = select({ class: "param-mode" }, [["values", "values"], ["range", "range"], ["distribution", "distribution"], ["profiles", "archived profiles"]], "range");
    const values = input({ type: "text", class: "param-values", placeholder: "e.g. 2e-12, 4e-12" });
    const low = input({ type: "number", step: "any", class: "param-low" });
    const high = input({ type: "number", step: "any", class: "param-high" });
    const steps = input({ type: "number", step: "1", min: "1", value: "3", class: "param-steps" });
    const scale = select({ class: "param-scale" }, [["linear", "linear"], ["log", "log"]], "linear");
    const distKind = select({ class: "param-dist" }, [["uniform", "uniform (low, high)"], ["normal", "normal (mean, std)"], ["lognormal", "lognormal (median, sigma)"]], "uniform");
    const distA = input({ type: "number", step: "any", class: "param-dist-a" });
    const distB = input({ type: "number", step: "any", class: "param-dist-b" });
    const profileList = h("div", { class: "param-profiles", role: "group", "aria-label": "Archived scenarios whose profile to try" });
    const remove = h("button", { type: "button", class: "small danger", onclick: () => removeRow(row) }, "Remove");
    const panels = {
      values: h("div", { class: "study-inline" }, field("", "Values", values)),
      range: h("div", { class: "study-inline" }, field("", "From", low), field("", "to", high), field("", "Steps (grid)", steps), field("", "Scale", scale)),
      distribution: h("div", { class: "study-inline" }, field("", "Distribution", distKind), field("", "first", distA), field("", "second", distB)),
      profiles: h("div", { class: "field" }, profileList, h("p", { class: "field-error", role: "alert" })),
    };
    row.element = h("div", { class: "param-row" }, h("div", { class: "study-inline" }, field("", "Path", pathSelect), field("", "Given as", mode), remove), ...Object.values(panels), h("p", { class: "field-error", role: "alert" }));
    row.refresh = () => {
      const chosen = pathSelect.value || path;
      const profile = mode.value === "profiles";
      fillPathSelect(pathSelect, profile ? fields.profiles : fields.numbers, chosen);
      path = undefined;
      for (const [key, panel] of Object.entries(panels)) panel.hidden = key !== mode.value;
      const current = get(base?.scenario, pathSelect.value);
      if (typeof current === "number" && low.value === "" && high.value === "") {
        low.value = String(current / 2);
        high.value = String(current * 2);
      }
      profileList.replaceChildren(
        ...(archived.length ? archived : []).map((s) => h("label", { class: "check" }, h("input", { type: "checkbox", value: s.id }), ` ${s.name} (v${s.latest_version})`)),
        archived.length ? null : h("span", { class: "hint" }, "The archive holds no scenario."),
      );
    };
    mode.addEventListener("change", row.refresh);
    /** The spec as sent (profiles are fetched), and how many values a grid takes from it. */
    row.count = () => (mode.value === "values" ? parseList(values.value).length : mode.value === "range" ? (num(steps) ?? NaN) : mode.value === "profiles" ? profileList.querySelectorAll("input:checked").length : NaN);
    row.spec = async () => {
      const spec = { path: pathSelect.value };
      if (mode.value === "values") spec.values = parseList(values.value);
      else if (mode.value === "range") {
        spec.range = [num(low), num(high)];
        if (designKind.value === "grid") spec.steps = num(steps);
        if (scale.value === "log") spec.scale = "log";
      } else if (mode.value === "distribution") {
        const [a, b] = { uniform: ["low", "high"], normal: ["mean", "std"], lognormal: ["median", "sigma"] }[distKind.value];
        spec.distribution = { kind: distKind.value, [a]: num(distA), [b]: num(distB) };
      } else {
        const ids = [...profileList.querySelectorAll("input:checked")].map((c) => c.value);
        const docs = await Promise.all(ids.map((id) => api.getScenario(id)));
        spec.values = docs.map((d) => get(d.scenario, spec.path)).filter((v) => v !== undefined);
      }
      return spec;
    };
    row.path = () => pathSelect.value;
    row.setIndex = (i) => {
      row.element.dataset.field = `parameters[${i}]`;
      const at = (el, key) => (el.closest(".field").dataset.field = `parameters[${i}]${key}`);
      at(pathSelect, ".path");
      for (const el of [values]) at(el, ".values");
      for (const el of [low, high]) at(el, ".range");
      at(steps, ".steps");
      at(scale, ".scale");
      for (const el of [distKind, distA, distB]) at(el, ".distribution");
      panels.profiles.dataset.field = `parameters[${i}].values`;
    };
    rows.push(row);
    paramRows.append(row.element);
    rows.forEach((r, i) => r.setIndex(i));
    row.refresh();
    if (path === undefined) update();
    return row;
  }
  function removeRow(row) {
    rows.splice(rows.indexOf(row), 1);
    row.element.remove();
    rows.forEach((r, i) => r.setIndex(i));
    update();
  }

  function tolerance() {
    return { [bTolKind.value]: num(bTol) };
  }

  /** The member count (or the expected boundary runs) for what the form holds now. */
  function update() {
    const kind = designKind.value;
    paramsSet.hidden = kind === "boundary";
    sampled.hidden = !["random", "lhs", "sobol"].includes(kind);
    seed.closest(".field").hidden = kind === "sobol";
    boundary.hidden = kind !== "boundary";
    if (kind === "boundary") {
      const [low, high, probes, tol] = [num(bLow), num(bHigh), num(bProbes), tolerance()];
      const across = parseList(bAcrossValues.value).length;
      if (!(low < high) || !(probes >= 1) || !(Object.values(tol)[0] > 0)) {
        count.textContent = "Expected runs: give a range low < high, probes ≥ 1 and a positive tolerance.";
        return;
      }
      const [fewest, most] = boundaryRuns(low, high, probes, tol);
      const curves = bAcross.value ? Math.max(across, 1) : 1;
      const per = fewest === most ? `${most}` : `${fewest}–${most}`;
      count.textContent = `Expected runs: about ${per} per curve${curves > 1 ? ` × ${curves} curves` : ""} (the first round of ${Math.max(probes, 2)} only, if the verdict never flips).`;
      count.dataset.members = String(most * curves);
      return;
    }
    if (!rows.length) {
      count.textContent = "Add a parameter.";
      return;
    }
    const members = kind === "grid" ? rows.reduce((n, r) => n * r.count(), 1) : num(samples);
    count.dataset.members = String(members);
    count.textContent = Number.isFinite(members) && members > 0 ? `${members} member${members === 1 ? "" : "s"}` : kind === "grid" ? "A grid needs values or a range with steps for every parameter (no distributions)." : "Give the number of samples.";
  }

  async function definition() {
    const kind = designKind.value;
    const spec = structuredClone(base.spec);
    const shortened = num(duration);
    if (shortened !== undefined) {
      // A duration applies to the base as a document: presets and archived scenarios are sent whole.
      spec.scenario = { ...structuredClone(base.scenario), duration_s: shortened };
      delete spec.preset;
      delete spec.scenario_id;
      delete spec.version;
    }
    const design = { kind };
    if (kind === "random" || kind === "lhs") Object.assign(design, { samples: num(samples), seed: num(seed) });
    if (kind === "sobol") design.samples = num(samples);
    if (kind === "boundary") {
      Object.assign(design, { parameter: bParam.value, range: [num(bLow), num(bHigh)], verdict: bVerdict.value, tolerance: tolerance(), probes: num(bProbes) });
      if (bAcross.value) design.across = { path: bAcross.value, values: parseList(bAcrossValues.value) };
    }
    return {
      name: name.value,
      base: spec,
      analysis: "transient",
      parameters: kind === "boundary" ? [] : await Promise.all(rows.map((r) => r.spec())),
      design,
      keep_traces: keep.value,
    };
  }

  /**
   * The API's fields as the form names them: a member's value (`members[3].<path>`) goes
   * beside the parameter with that path (or the boundary's), saying which member; a
   * document base's fields beside the base.
   */
  function placeable(errors) {
    return errors.map((e) => {
      const field = String(e.field || "");
      const m = field.match(/^members\[(\d+)\]\.(.+)$/);
      if (m) {
        const i = rows.findIndex((r) => r.path() === m[2]);
        const at = i >= 0 ? `parameters[${i}]` : m[2] === bParam.value ? "design.parameter" : m[2] === bAcross.value ? "design.across.values" : "base";
        return { field: at, message: `member ${m[1]} (${m[2]}): ${e.message}` };
      }
      if (field.startsWith("base.scenario.") && field !== "base.scenario.duration_s") return { field: "base", message: `${field.slice(5)}: ${e.message}` };
      return e;
    });
  }

  async function submit(event) {
    event.preventDefault();
    clearFieldErrors(form);
    problems.replaceChildren();
    if (!base) {
      problems.replaceChildren(problemList("Choose a base scenario first.", []));
      return;
    }
    submitButton.disabled = true;
    submitStatus.textContent = "Submitting…";
    try {
      const study = await api.createStudy(await definition());
      routes.navigate(routes.studies(study.id));
    } catch (e) {
      if (!(e instanceof api.ApiError)) {
        problems.replaceChildren(problemList(`Could not reach the server: ${e.message}`, []));
        return;
      }
      const unplaced = showFieldErrors(form, placeable(e.errors));
      const title = e.errors.length ? `The server refused the study: ${e.errors.length} problem${e.errors.length > 1 ? "s" : ""}${unplaced.length ? "" : ", marked beside their fields"}.` : `${e.title}: ${e.message}`;
      problems.replaceChildren(problemList(title, unplaced));
    } finally {
      submitStatus.textContent = "";
      submitButton.disabled = Boolean(submitRefusal);
    }
  }

  chooseBase();
  addParameter("hydraulics.leakage_coefficient");
  addParameter("controller.pid.kp");
  designKind.addEventListener("change", () => rows.forEach((r) => r.refresh()));
}
