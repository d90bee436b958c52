// Metrics and verdicts as the API reports them (docs/SIM_CORE_API.md), shown for one job or
// side by side for several. Names not listed here still show, labelled by their key.

import { h, titledCard } from "./dom.js";
import { formatNumber } from "./plots.js";

const LABELS = {
  frequency_min_hz: "frequency min",
  frequency_max_hz: "frequency max",
  frequency_mean_hz: "frequency mean",
  frequency_rms_error_hz: "frequency RMS error",
  max_deviation_pct: "max deviation",
  peak_pressure_mpa: "peak |pressure|",
  max_swashplate_deg: "max |swash plate|",
  actuator_at_stop_s: "actuator at stop",
  command_saturated_s: "command saturated",
  "energy.efficiency": "efficiency",
  "energy.input_kj": "energy in",
  "energy.output_kj": "energy out",
  "energy.losses_kj": "losses",
  "energy.viscous_kj": "· viscous",
  "energy.windage_kj": "· windage",
  "energy.leakage_kj": "· leakage",
  "energy.relief_kj": "· relief valve",
  "energy.stored_change_kj": "Δ stored",
  "energy.residual_kj": "energy residual",
  "accuracy.step_s": "step",
  "accuracy.estimated_error_hz": "estimated error",
};

const UNITS = [
  ["_hz", "Hz"],
  ["_pct", "%"],
  ["_mpa", "MPa"],
  ["_deg", "°"],
  ["_kj", "kJ"],
  ["_rpm", "rpm"],
  ["_s", "s"],
];

/** Flatten nested objects to dotted paths: {a: {b: 1}} → [["a.b", 1]]. Arrays stay values. */
export function flatten(obj, prefix = "", out = []) {
  for (const [k, v] of Object.entries(obj || {})) {
    const path = prefix ? `${prefix}.${k}` : k;
    if (v && typeof v === "object" && !Array.isArray(v)) flatten(v, path, out);
    else out.push([path, v]);
  }
  return out;
}

export function metricLabel(path) {
  return LABELS[path] || path.replace(/^energy\./, "energy ").replace(/_(hz|pct|mpa|deg|kj|rpm|s)$/, "").replaceAll("_", " ");
}

/** A metric's unit from its name ("" for none; efficiency is a fraction). */
export const metricUnit = (path) => UNITS.find(([suffix]) => path.endsWith(suffix))?.[1] ?? "";

/**
 * A setting as the user would type it: 0.01, 0.001, then 1e-4, 2.5e-5 (six significant
 * digits at most), not the legend's fixed-width 1.000e-4.
 */
export function formatSetting(v) {
  if (!Number.isFinite(v)) return String(v);
  const rounded = Number(v.toPrecision(6));
  return Math.abs(rounded) < 1e-3 && rounded !== 0 ? rounded.toExponential() : String(rounded);
}

/** A small frequency in two digits, "5.0e-7 Hz" ("2.0e0 Hz", not "2.0e+0"): all an estimate is worth. */
const twoDigitsHz = (hz) => (Number.isFinite(hz) ? `${hz.toExponential(1).replace("e+", "e")} Hz` : "–");

/** An estimated frequency error, "± 5.0e-7 Hz". */
export const formatError = (hz) => (Number.isFinite(hz) ? `± ${twoDigitsHz(hz)}` : "–");

/** A metric value with its unit (efficiency, a fraction, is shown in %). */
export function metricValue(path, v) {
  if (typeof v !== "number") return v === null || v === undefined ? "–" : String(v);
  if (path === "energy.efficiency") return `${(v * 100).toFixed(2)} %`;
  if (path === "accuracy.step_s") return `${formatSetting(v)} s`;
  if (path === "accuracy.estimated_error_hz") return formatError(v);
  const unit = metricUnit(path);
  return unit ? `${formatNumber(v)} ${unit}` : formatNumber(v);
}

/** Known metrics in the order of MODEL.md §8, then any others in the order reported. */
export function orderedMetrics(metrics) {
  const order = Object.keys(LABELS);
  const rank = (path) => (order.includes(path) ? order.indexOf(path) : order.length);
  return flatten(metrics)
    .map((row, i) => [row, i])
    .sort((a, b) => rank(a[0][0]) - rank(b[0][0]) || a[1] - b[1])
    .map(([row]) => row);
}

export function metricRows(metrics) {
  const rows = orderedMetrics(metrics);
  return titledCard(
    "Metrics",
    rows.length
      ? h(
          "table",
          { class: "compact metrics" },
          h("tbody", {}, ...rows.map(([path, v]) => h("tr", {}, h("th", { scope: "row" }, metricLabel(path)), h("td", { class: "num" }, metricValue(path, v))))),
        )
      : null,
    "No metrics reported.",
  );
}

export function verdictBadge(verdict) {
  return h("span", { class: `badge ${verdict.passed ? "pass" : "fail"}` }, verdict.passed ? "pass" : "fail");
}

export function verdictMargin(verdict) {
  return Number.isFinite(verdict.worst_margin) ? `${formatNumber(verdict.worst_margin)} ${verdict.margin_unit || ""}`.trim() : "–";
}

/** `onJump(t)` zooms the plots to a violation; null where there is nothing to zoom. */
export function verdictList(verdicts, onJump) {
  return titledCard(
    "Verdicts",
    verdicts.length
      ? h(
          "ul",
          { class: "verdicts" },
          ...verdicts.map((v) =>
            h(
              "li",
              {},
              h("div", { class: "verdict-head" }, verdictBadge(v), h("strong", {}, v.name)),
              v.description ? h("p", { class: "hint" }, v.description) : null,
              h(
                "p",
                { class: "verdict-detail" },
                `worst margin ${verdictMargin(v)}`,
                Number.isFinite(v.checked_s) ? ` · judged ${formatNumber(v.checked_s)} s` : null,
                Number.isFinite(v.first_violation_s)
                  ? [" · first violation ", onJump ? h("button", { type: "button", class: "link", onclick: () => onJump(v.first_violation_s), title: "Zoom the plots to this instant" }, `t = ${formatNumber(v.first_violation_s)} s`) : `t = ${formatNumber(v.first_violation_s)} s`]
                  : null,
              ),
            ),
          ),
        )
      : null,
    "No verdicts reported.",
  );
}

/** A result's accuracy as metrics: what study members report beside their other metrics. */
export const ACCURACY_METRICS = ["accuracy.step_s", "accuracy.estimated_error_hz"];

/**
 * The metrics a job's `accuracy` adds, under the names study members report them by
 * (`accuracy.step_s`, `accuracy.estimated_error_hz`); none when it has no accuracy.
 */
export const accuracyMetrics = (accuracy) => (accuracy ? Object.fromEntries(ACCURACY_METRICS.map((key) => [key, accuracy[key.replace(/^accuracy\./, "")]])) : {});

/**
 * A job's `accuracy` (null for characteristic, failed and older jobs): the step and where it
 * came from, the tolerance, the estimated error against it, why this step, the companion at
 * half the step the estimate comes from, and the steps tried before. Each value's cell
 * carries `data-accuracy` (the API's name) and `data-value` (the API's number).
 */
export function accuracyCard(accuracy) {
  if (!accuracy) return titledCard("Accuracy", null, "No accuracy reported for this job.");
  const a = accuracy;
  const cell = (key, text, ...extra) => h("td", { class: "num", dataset: { accuracy: key, value: String(a[key]) } }, text, ...extra);
  const row = (label, td) => h("tr", {}, h("th", { scope: "row" }, label), td);
  const within = a.within_tolerance === true;
  const rejected = a.rejected || [];
  return h(
    "section",
    { class: "card accuracy", id: "accuracy" },
    h("h3", {}, "Accuracy"),
    h(
      "p",
      { class: "accuracy-mark" },
      h("span", { class: `badge ${within ? "pass" : "fail"}`, dataset: { accuracy: "within_tolerance", value: String(a.within_tolerance) } }, within ? "within tolerance" : "outside tolerance"),
    ),
    h(
      "table",
      { class: "compact" },
      h(
        "tbody",
        {},
        row("step", cell("step_s", `${formatSetting(a.step_s)} s`, " ", h("span", { class: "hint", dataset: { accuracy: "step_source" } }, a.step_source))),
        row("tolerance", cell("tolerance_hz", `${formatSetting(a.tolerance_hz)} Hz`)),
        row("estimated error", cell("estimated_error_hz", formatError(a.estimated_error_hz))),
        row("companion step", cell("companion_step_s", `${formatSetting(a.companion_step_s)} s`)),
        row("companion differs by", cell("companion_difference_hz", twoDigitsHz(a.companion_difference_hz))),
      ),
    ),
    h("p", { class: "hint", dataset: { accuracy: "why" } }, a.why),
    h("p", { class: "hint" }, "The error is estimated from the companion run at half the step."),
    rejected.length
      ? h(
          "div",
          { dataset: { accuracy: "rejected" } },
          h("p", {}, `Steps tried first and rejected (${rejected.length}):`),
          h("ul", { class: "rejected-steps" }, ...rejected.map((r) => h("li", { dataset: { step: String(r.step_s), error: String(r.estimated_error_hz) } }, `${formatSetting(r.step_s)} s: ${formatError(r.estimated_error_hz)}`))),
        )
      : null,
  );
}
