// A `characteristic` job: output speed against load torque per input speed (the paper's
// Fig. 8), the simulated points beside the closed-form eq. (10) line of each speed.

import * as api from "./api.js";
import { h } from "./dom.js";
import { createPlot, formatNumber, seriesColour, uPlot, widthOf } from "./plots.js";

/** The plots `renderCharacteristic` draws; the job view destroys them. */
export const CHARACTERISTIC_PLOTS = { curves: "characteristic", residual: "characteristic-residual" };

/** Draw into `body` of the job view; `life` is that view's (routedView in dom.js). */
export async function renderCharacteristic(body, job, life) {
  const target = h("div", { class: "plot" });
  const residualTarget = h("div", { class: "plot" });
  const table = h("div");
  body.replaceChildren(
    h(
      "div",
      { class: "characteristic" },
      h(
        "section",
        { class: "card" },
        h("h3", {}, "Mechanical characteristics (paper Fig. 8)"),
        h("p", { class: "hint" }, "Dots: simulated steady output speed, GCU off, swash plate held. Dashed: the closed-form slope of eq. (10), drawn through the centroid of each speed's points."),
        target,
        h("h3", {}, "Simulated minus eq. (10) line"),
        h("p", { class: "hint" }, "The curves of all input speeds nearly coincide (the droop does not depend on the swash-plate angle); their differences from the closed form show here."),
        residualTarget,
      ),
      table,
    ),
  );
  let result;
  try {
    result = await api.characteristic(job.id);
  } catch (e) {
    target.replaceChildren(h("p", { class: "problems" }, `Could not load the curves: ${e.message}`));
    return;
  }
  if (life.ended) return;
  const curves = result?.curves || result?.characteristic?.curves || [];
  const tables = curves.map((c) => {
    const xs = c.points.map((p) => p[0]);
    const ys = c.points.map((p) => p[1]);
    const mx = xs.reduce((a, b) => a + b, 0) / xs.length;
    const my = ys.reduce((a, b) => a + b, 0) / ys.length;
    const closed = xs.map((x) => my + c.closed_form_slope_rpm_per_nm * (x - mx));
    return [xs, ys, closed];
  });
  const data = tables.length ? uPlot.join(tables) : [[], []];
  const residuals = tables.length ? uPlot.join(tables.map(([xs, ys, closed]) => [xs, ys.map((y, i) => y - closed[i])])) : [[], []];
  const series = curves.flatMap((c, i) => [
    { label: `${formatNumber(c.input_rpm)} rpm`, colour: seriesColour(i), line: false, points: true },
    { label: `eq. (10), ${formatNumber(c.input_rpm)} rpm`, colour: seriesColour(i), dash: [6, 4], width: 1 },
  ]);
  createPlot(target, {
    name: CHARACTERISTIC_PLOTS.curves,
    xLabel: "output torque (N·m)",
    yLabel: "output speed (rpm)",
    series,
    data,
    width: widthOf(target, 800),
    height: 360,
  });
  createPlot(residualTarget, {
    name: CHARACTERISTIC_PLOTS.residual,
    xLabel: "output torque (N·m)",
    yLabel: "Δ speed (rpm)",
    series: curves.map((c, i) => ({ label: `${formatNumber(c.input_rpm)} rpm`, colour: seriesColour(i), points: true, width: 1 })),
    data: residuals,
    width: widthOf(residualTarget, 800),
    height: 200,
  });
  table.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h3", {}, "Droop slopes"),
      h(
        "table",
        { class: "compact" },
        h(
          "thead",
          {},
          h("tr", {}, ...["input speed (rpm)", "simulated (rpm/N·m)", "eq. (10) (rpm/N·m)", "difference", "R²"].map((t) => h("th", { scope: "col" }, t))),
        ),
        h(
          "tbody",
          {},
          ...curves.map((c) =>
            h(
              "tr",
              {},
              h("th", { scope: "row", class: "num" }, formatNumber(c.input_rpm)),
              h("td", { class: "num" }, formatNumber(c.slope_rpm_per_nm)),
              h("td", { class: "num" }, formatNumber(c.closed_form_slope_rpm_per_nm)),
              h("td", { class: "num" }, `${((c.slope_rpm_per_nm / c.closed_form_slope_rpm_per_nm - 1) * 100).toFixed(3)} %`),
              h("td", { class: "num" }, c.r_squared.toFixed(6)),
            ),
          ),
        ),
      ),
    ),
  );
}
