// The scenario editor: start from a preset (or an archived scenario), edit the fields users
// change most in a form or the whole document as JSON, submit, and show the API's
// validation errors beside the fields they name. A profile may also come from a recording
// (recordings.js): the scenario then holds the recording's spec until the server resolves it.

import * as api from "./api.js";
import { mountArchivePicker } from "./archive-widgets.js";
import { breakpointTable } from "./breakpoints.js";
import { clearFieldErrors, h, nextId, problemList, routedView, showFieldErrors } from "./dom.js";
import { run } from "./jobs.js";
import { createPlot, destroyPlots, widthOf } from "./plots.js";
import { QUANTITIES, RECORDING_PLOTS, cachedPreview, isRecordingSpec, previewOf, provenanceLine, recordingPanel } from "./recordings.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

const PREVIEWS = ["preview-n2", "preview-load", ...RECORDING_PLOTS];

/** The breakpoints (and provenance) a recording replaced, by profile path, for "Remove recording". */
const replaced = new Map();

/** What the editor holds between visits: the scenario being edited and how it is shown. */
const state = {
  scenario: null,
  analysis: "transient",
  label: "",
  source: "",
  archived: null,
  mode: "form",
};

/**
 * Replace what the editor holds. `archived` = `{scenario_id, version}` when the scenario
 * comes from the archive: submitted unchanged, the job then points at that version instead
 * of carrying a copy.
 */
function loadIntoEditor({ scenario, analysis, label, source, archived }) {
  state.scenario = structuredClone(scenario);
  state.analysis = analysis || "transient";
  state.label = label || "";
  state.source = source || "";
  state.archived = archived ? { ...archived, document: JSON.stringify(scenario) } : null;
  replaced.clear();
}

/** Open the editor on `{scenario, analysis, label, source, archived}` (e.g. "edit as new run" from a job). */
export function openInEditor(picked) {
  loadIntoEditor(picked);
  routes.navigate(routes.editor());
}

/** The scenario the editor holds (a copy), or null before it has held one. */
export const editorScenario = () => (state.scenario ? { scenario: structuredClone(state.scenario), source: state.source } : null);

const get = (obj, path) => path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);
function set(obj, path, value) {
  const keys = path.split(".");
  const last = keys.pop();
  let o = obj;
  for (const k of keys) o = o[k] ??= {};
  o[last] = value;
}
function unset(obj, path) {
  const keys = path.split(".");
  const last = keys.pop();
  const parent = get(obj, keys.join("."));
  if (parent && typeof parent === "object") delete parent[last];
}

/** `#/new`: the editor; a submitted job opens in its own view. */
export const render = routedView(async (container, _params, life) => {
  life.add(() => destroyPlots(PREVIEWS));
  const [presets, limits] = await Promise.all([api.presets(), api.limits()]);
  if (life.ended) return;
  if (!state.scenario) {
    const first = presets.find((p) => p.name === "b737-mission") || presets[0];
    applyPreset(first);
  }

  const problems = h("div", { class: "problems", role: "alert", "aria-live": "assertive" });
  const formPane = h("div", { class: "form-pane" });
  const jsonPane = h("div", { class: "json-pane" });
  const submitRefusal = session.needsRole("editor");
  const submitButton = h("button", session.guard({ type: "submit", class: "primary" }, submitRefusal), "Run simulation");
  const submitStatus = h("span", { class: "submit-status", role: "status" }, submitRefusal ? `Running ${submitRefusal}.` : "");

  function applyPreset(preset) {
    loadIntoEditor({
      scenario: preset.scenario,
      analysis: preset.analysis || "transient",
      label: preset.name,
      source: `preset ${preset.name}`,
    });
  }

  // Source: preset, archive, analysis, label.
  const presetSelect = h(
    "select",
    {
      id: "preset",
      onchange: () => {
        const preset = presets.find((p) => p.name === presetSelect.value);
        if (!preset) return;
        applyPreset(preset);
        renderBody();
      },
    },
    h("option", { value: "" }, "— choose —"),
    ...presets.map((p) => h("option", { value: p.name, selected: state.source === `preset ${p.name}` }, p.name)),
  );
  const presetDescription = h("p", { class: "hint", id: "preset-description" });
  const describePreset = () => {
    const p = presets.find((x) => x.name === presetSelect.value);
    presetDescription.textContent = p ? p.description : state.source ? `From ${state.source}.` : "";
  };
  presetSelect.addEventListener("change", describePreset);

  const archiveSlot = h("div", { class: "field archive-slot", hidden: true });
  mountArchivePicker(
    archiveSlot,
    (picked) => {
      loadIntoEditor(picked);
      presetSelect.value = "";
      renderBody();
    },
    () => {
      const scenario = state.mode === "json" ? parseJsonPane() : state.scenario;
      return scenario && { scenario, analysis: state.analysis, archived: state.archived };
    },
  );

  const analysisSelect = h(
    "select",
    { id: "analysis", onchange: () => (state.analysis = analysisSelect.value) },
    h("option", { value: "transient" }, "transient run"),
    h("option", { value: "characteristic" }, "characteristic (Fig. 8)"),
  );
  const labelInput = h("input", {
    id: "label",
    type: "text",
    maxlength: limits.labelChars,
    autocomplete: "off",
    oninput: () => (state.label = labelInput.value),
  });

  const modeButtons = ["form", "json"].map((mode) =>
    h(
      "button",
      {
        type: "button",
        class: "tab",
        "aria-pressed": String(state.mode === mode),
        dataset: { mode },
        onclick: () => switchMode(mode),
      },
      mode === "form" ? "Form" : "Whole scenario as JSON",
    ),
  );

  const form = h(
    "form",
    { class: "editor", novalidate: true, "aria-labelledby": "editor-title", onsubmit: submit },
    h(
      "div",
      { class: "editor-head card" },
      h("h2", { id: "editor-title" }, "New run"),
      h(
        "div",
        { class: "source-grid" },
        h("div", { class: "field" }, h("label", { for: "preset" }, "Preset"), presetSelect),
        archiveSlot,
        h("div", { class: "field" }, h("label", { for: "analysis" }, "Analysis"), analysisSelect),
        h("div", { class: "field" }, h("label", { for: "label" }, "Label"), labelInput),
        h("div", { class: "submit-area" }, submitButton, submitStatus),
      ),
      presetDescription,
      h("div", { class: "tabs", role: "group", "aria-label": "Edit as" }, ...modeButtons),
    ),
    problems,
    formPane,
    jsonPane,
  );
  container.replaceChildren(form);

  function switchMode(mode) {
    if (mode === state.mode) return;
    if (mode === "form") {
      const parsed = parseJsonPane();
      if (!parsed) return;
      state.scenario = parsed;
    }
    state.mode = mode;
    renderBody();
  }

  function parseJsonPane() {
    const area = jsonPane.querySelector("textarea");
    const slot = jsonPane.querySelector(".field-error");
    try {
      const parsed = JSON.parse(area.value);
      if (typeof parsed !== "object" || parsed === null || Array.isArray(parsed)) throw new Error("the scenario must be a JSON object");
      slot.textContent = "";
      area.removeAttribute("aria-invalid");
      return parsed;
    } catch (e) {
      slot.textContent = `Not valid JSON: ${e.message}`;
      area.setAttribute("aria-invalid", "true");
      area.focus();
      return null;
    }
  }

  function renderBody() {
    destroyPlots(PREVIEWS);
    clearFieldErrors(form);
    problems.replaceChildren();
    analysisSelect.value = state.analysis;
    labelInput.value = state.label;
    describePreset();
    for (const b of modeButtons) b.setAttribute("aria-pressed", String(b.dataset.mode === state.mode));
    formPane.hidden = state.mode !== "form";
    jsonPane.hidden = state.mode !== "json";
    if (state.mode === "json") {
      const errId = nextId("err");
      jsonPane.replaceChildren(
        h(
          "div",
          { class: "field card", dataset: { field: "scenario" } },
          h("label", { for: "scenario-json" }, "Scenario (JSON; fields left out take their defaults)"),
          h("textarea", { id: "scenario-json", spellcheck: "false", rows: "24", "aria-describedby": errId }, JSON.stringify(state.scenario, null, 2)),
          h("p", { class: "field-error", id: errId, role: "alert" }),
        ),
      );
      formPane.replaceChildren();
    } else {
      jsonPane.replaceChildren();
      renderForm();
    }
  }

  /** A number at `path`; with `optional`, a blank field removes the key (the server's default applies). */
  function numberField(path, label, hint, { optional = false } = {}) {
    const id = nextId("f");
    const errId = nextId("err");
    const input = h("input", {
      id,
      type: "number",
      step: "any",
      inputmode: "decimal",
      value: String(get(state.scenario, path) ?? ""),
      "aria-describedby": errId,
      oninput: () => {
        const v = input.valueAsNumber;
        const blank = optional && input.value === "" && !input.validity.badInput;
        input.classList.toggle("invalid", !blank && !Number.isFinite(v));
        if (blank) unset(state.scenario, path);
        else if (Number.isFinite(v)) {
          set(state.scenario, path, v);
          if (path === "duration_s") updatePreviews();
        }
      },
    });
    return h(
      "div",
      { class: "field", dataset: { field: path } },
      h("label", { for: id }, label),
      input,
      hint ? h("span", { class: "hint" }, hint) : null,
      h("p", { class: "field-error", id: errId, role: "alert" }),
    );
  }

  const previews = {};
  function previewData(points) {
    const duration = state.scenario.duration_s || 0;
    const sorted = [...points].filter((p) => p.every(Number.isFinite));
    if (!sorted.length) return [[0], [null]];
    const xs = sorted.map((p) => p[0]);
    const ys = sorted.map((p) => p[1]);
    // Profiles hold their first value before the first point and their last after the last.
    if (xs[0] > 0) {
      xs.unshift(0);
      ys.unshift(ys[0]);
    }
    if (xs[xs.length - 1] < duration) {
      xs.push(duration);
      ys.push(ys[ys.length - 1]);
    }
    return [xs, ys];
  }
  /** A profile's breakpoints: its own, or those its recording was previewed as (none yet otherwise). */
  function profilePoints(path) {
    const value = get(state.scenario, path);
    if (isRecordingSpec(value)) return cachedPreview(value)?.breakpoints || [];
    return Array.isArray(value) ? value : [];
  }
  function updatePreviews() {
    previews.n2?.setData(previewData(profilePoints("engine.n2_rpm")));
    previews.load?.setData(previewData(profilePoints("load.power_kw")));
  }

  const ratedRpm = () => get(state.scenario, "engine.n2_rated_rpm");

  /** The previewed recording `spec` goes into the scenario at the profile's path. */
  function useRecording(key, { spec, ratedRpm: rated }) {
    const { path, sourcePath } = QUANTITIES[key];
    const current = get(state.scenario, path);
    if (Array.isArray(current)) replaced.set(path, { rows: current, source: get(state.scenario, sourcePath) });
    set(state.scenario, path, spec);
    // The server records the new provenance when it resolves the spec.
    unset(state.scenario, sourcePath);
    if (key === "n2" && spec.unit === "%") set(state.scenario, "engine.n2_rated_rpm", rated);
    renderBody();
  }

  /** The card's body while the profile holds a recording spec: what it is, and the ways back. */
  function recordedBody(key, spec) {
    const { path, sourcePath } = QUANTITIES[key];
    const count = h("span", { class: "rec-held-count" }, "… breakpoints");
    const slot = h("p", { class: "field-error", role: "alert" });
    const asBreakpoints = async () => {
      slot.textContent = "";
      try {
        const answer = await previewOf(key, spec, ratedRpm());
        set(state.scenario, path, answer.breakpoints.map((p) => [...p]));
        set(state.scenario, sourcePath, answer.source);
        renderBody();
      } catch (e) {
        slot.textContent = `Could not read the recording: ${e.errors?.[0]?.message || e.message}`;
      }
    };
    const remove = () => {
      const before = replaced.get(path);
      const first = cachedPreview(spec)?.breakpoints?.[0];
      set(state.scenario, path, before ? before.rows : first ? [[0, first[1]]] : []);
      if (before?.source) set(state.scenario, sourcePath, before.source);
      replaced.delete(path);
      renderBody();
    };
    previewOf(key, spec, ratedRpm()).then(
      (answer) => {
        count.textContent = `${answer.breakpoints.length} breakpoints`;
        if (count.isConnected) updatePreviews();
      },
      (e) => {
        count.textContent = "breakpoints not known";
        slot.textContent = `The server refuses this recording: ${e.errors?.[0]?.message || e.message}`;
      },
    );
    return h(
      "div",
      { class: "recorded", dataset: { field: path } },
      h("p", { class: "rec-held" }, `from recording ${spec.name || "(pasted)"}: `, count),
      h(
        "div",
        { class: "actions" },
        h("button", { type: "button", class: "small rec-edit", onclick: asBreakpoints }, "Edit as breakpoints"),
        h("button", { type: "button", class: "small danger rec-remove", onclick: remove }, "Remove recording"),
      ),
      slot,
    );
  }

  /** The card's body while the profile holds breakpoints: the table, and the recording they came from if any. */
  function tableBody(key, title, valueLabel) {
    const { path, sourcePath } = QUANTITIES[key];
    const source = get(state.scenario, sourcePath);
    const origin = source && typeof source === "object" ? h("p", { class: "hint rec-origin" }, provenanceLine(source)) : null;
    const table = breakpointTable({
      field: path,
      caption: title,
      columns: ["t (s)", valueLabel],
      rowName: "breakpoint",
      minRows: 1,
      rows: profilePoints(path),
      newRow: (rows) => {
        const last = rows[rows.length - 1] || [0, 0];
        return [last[0] + 1, last[1]];
      },
      onChange: (rows) => {
        set(state.scenario, path, rows);
        // Edited by hand, the breakpoints are no longer the recording's.
        if (get(state.scenario, sourcePath)) {
          unset(state.scenario, sourcePath);
          origin?.replaceChildren("Edited by hand: no longer the recording's breakpoints.");
        }
        updatePreviews();
      },
    });
    return h("div", { class: "profile-table" }, origin, table.element);
  }

  function profileCard(key, title, valueLabel) {
    const { path } = QUANTITIES[key];
    const plotTarget = h("div", { class: "preview", "aria-hidden": "true" });
    const value = get(state.scenario, path);
    const spec = isRecordingSpec(value) ? value : null;
    const panel = recordingPanel({ quantity: key, initial: spec, ratedRpm: ratedRpm(), onUse: (previewed) => useRecording(key, previewed) });
    const card = h(
      "fieldset",
      { class: "card profile", dataset: { profile: path } },
      h("legend", {}, title),
      h("div", { class: "profile-grid" }, spec ? recordedBody(key, spec) : tableBody(key, title, valueLabel), plotTarget),
      panel.element,
    );
    return { card, plotTarget, key, valueLabel };
  }

  function renderForm() {
    const n2 = profileCard("n2", "Engine N2 profile", "N2 (rpm)");
    const load = profileCard("load", "Load profile", "load (kW)");
    const windows = breakpointTable({
      field: "controller.pid_disconnected",
      caption: "PID-disconnect windows",
      columns: ["from t0 (s)", "to t1 (s)"],
      rowName: "window",
      rows: get(state.scenario, "controller.pid_disconnected") || [],
      newRow: (rows) => {
        const last = rows[rows.length - 1];
        return last ? [last[1] + 1, last[1] + 2] : [1, 2];
      },
      onChange: (rows) => set(state.scenario, "controller.pid_disconnected", rows),
    });
    formPane.replaceChildren(
      h(
        "div",
        { class: "editor-grid" },
        h("div", { class: "profiles" }, n2.card, load.card),
        h(
          "div",
          { class: "params" },
          h(
            "fieldset",
            { class: "card" },
            h("legend", {}, "Run and hydraulics"),
            numberField("duration_s", "Duration (s)"),
            numberField("hydraulics.leakage_coefficient", "Leakage coefficient K (m³/(s·Pa))", "default 2e-12; 3× for a worn pump"),
          ),
          h(
            "fieldset",
            { class: "card solver" },
            h("legend", {}, "Solver"),
            numberField("solver.tolerance_hz", "Frequency tolerance (Hz)", "default 0.01; the step is chosen to meet it", { optional: true }),
            numberField("solver.step_s", "Fixed step (s)", "blank = chosen from the tolerance", { optional: true }),
          ),
          h(
            "fieldset",
            { class: "card pid" },
            h("legend", {}, "PID governor"),
            numberField("controller.pid.kp", "kp (m/Hz)"),
            numberField("controller.pid.ki", "ki (m/(Hz·s))"),
            numberField("controller.pid.kd", "kd (m·s/Hz)"),
          ),
          h(
            "fieldset",
            { class: "card" },
            h("legend", {}, "PID-disconnect windows"),
            h("p", { class: "hint" }, "The PID is cut out for t0 ≤ t < t1 (paper Fig. 8)."),
            windows.element,
          ),
        ),
      ),
    );
    for (const p of [n2, load]) {
      previews[p.key] = createPlot(p.plotTarget, {
        name: `preview-${p.key}`,
        series: [{ label: p.valueLabel }],
        yLabel: p.valueLabel,
        data: [[0], [null]],
        width: widthOf(p.plotTarget, 420),
        height: 150,
        compact: true,
      });
    }
    updatePreviews();
  }

  function showProblems(title, errors) {
    problems.replaceChildren(problemList(title, errors));
  }

  async function submit(event) {
    event.preventDefault();
    clearFieldErrors(form);
    problems.replaceChildren();
    if (state.mode === "json") {
      const parsed = parseJsonPane();
      if (!parsed) return;
      state.scenario = parsed;
    } else if (form.querySelector("input.invalid")) {
      showProblems("Some fields do not hold a number.", []);
      form.querySelector("input.invalid").focus();
      return;
    }
    const { archived } = state;
    const submission =
      archived && JSON.stringify(state.scenario) === archived.document
        ? { scenario_id: archived.scenario_id, version: archived.version, analysis: state.analysis }
        : { scenario: state.scenario, analysis: state.analysis };
    if (state.label.trim()) submission.label = state.label.trim();
    submitButton.disabled = true;
    submitStatus.textContent = "Submitting…";
    try {
      await run(submission);
      submitStatus.textContent = "";
    } catch (e) {
      submitStatus.textContent = "";
      if (!(e instanceof api.ApiError)) {
        showProblems(`Could not reach the server: ${e.message}`, []);
        return;
      }
      // The API names fields inside the scenario by their path from the scenario root.
      const errors = e.errors.map((x) => ({ ...x, field: String(x.field || "").replace(/^scenario\./, "") }));
      const unplaced = state.mode === "form" ? showFieldErrors(formPane, errors) : errors;
      if (unplaced.length || !errors.length) {
        showProblems(e.status === 422 ? `The server rejected the scenario (${e.title}).` : `${e.title}: ${e.message}`, unplaced);
      } else {
        problems.replaceChildren(h("p", {}, `The server rejected the scenario: ${errors.length} field${errors.length > 1 ? "s" : ""} marked below.`));
      }
      if (state.mode === "json") jsonPane.querySelector("textarea")?.setAttribute("aria-invalid", "true");
    } finally {
      submitButton.disabled = Boolean(submitRefusal);
    }
  }

  renderBody();
});
