// uPlot helpers shared by every view: theme-aware options, bands and time markers drawn
// under the series, and the registry the browser test reads (`window.csdlab.plots`).

import uPlot from "../vendor/uplot/uPlot.esm.js";

export { uPlot };

/** Every live plot by name: the test hook reads `window.csdlab.plots.frequency.data`. */
export const registry = {};

/** The value of a CSS custom property of the scheme in force (app.css). */
export function cssVar(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

/** Series colours, readable on both schemes (set in app.css as --series-N). */
export function seriesColour(i) {
  return cssVar(`--series-${i % 8}`) || "#1f77b4";
}

function axis(label, extra = {}) {
  const text = cssVar("--text");
  const grid = cssVar("--grid");
  return {
    label,
    stroke: text,
    labelFont: "12px system-ui, sans-serif",
    font: "11px system-ui, sans-serif",
    grid: { stroke: grid, width: 1 },
    ticks: { stroke: grid, width: 1 },
    labelSize: 18,
    ...extra,
  };
}

/**
 * Time markers and bands drawn below the series.
 * `decor` = {
 *   hbands: [{from, to, fill}], hlines: [{y, stroke, dash}],
 *   xspans: [{from, to, fill}], xlines: [{x, stroke, dash, width}]
 * }
 */
function decorHook(decor) {
  return (u) => {
    const { ctx } = u;
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    for (const b of decor.hbands || []) {
      const y0 = u.valToPos(b.to, "y", true);
      const y1 = u.valToPos(b.from, "y", true);
      ctx.fillStyle = b.fill;
      ctx.fillRect(left, y0, width, y1 - y0);
    }
    for (const s of decor.xspans || []) {
      const x0 = u.valToPos(s.from, "x", true);
      const x1 = u.valToPos(s.to, "x", true);
      ctx.fillStyle = s.fill;
      ctx.fillRect(x0, top, x1 - x0, height);
    }
    const line = (x0, y0, x1, y1, stroke, dash, w) => {
      ctx.strokeStyle = stroke;
      ctx.lineWidth = (w || 1) * devicePixelRatio;
      ctx.setLineDash((dash || []).map((d) => d * devicePixelRatio));
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
    };
    for (const h of decor.hlines || []) {
      const y = u.valToPos(h.y, "y", true);
      line(left, y, left + width, y, h.stroke, h.dash, h.width);
    }
    for (const v of decor.xlines || []) {
      const x = u.valToPos(v.x, "x", true);
      line(x, top, x, top + height, v.stroke, v.dash, v.width);
    }
    ctx.restore();
  };
}

/**
 * One plot. `spec` = {name, title, xLabel, yLabel, series: [{label, colour?, points?, line?}],
 * data, width, height, syncKey?, decor?, yRange?, onZoom?(min, max), onReset?(), compact?}
 * `compact` drops the legend and the x-axis label (small previews).
 * With `onZoom`, a drag selects a window and the caller refetches it; without, uPlot zooms.
 */
export function createPlot(target, spec) {
  const series = [
    { label: spec.xLabel || "t (s)", value: (u, v) => (v == null ? "–" : formatNumber(v)) },
    ...spec.series.map((s, i) => {
      const colour = s.colour || seriesColour(i);
      const out = {
        label: s.label,
        stroke: colour,
        width: s.width || 1.5,
        spanGaps: true,
        value: (u, v) => (v == null ? "–" : formatNumber(v)),
      };
      if (s.line === false) out.paths = () => null;
      out.points = s.points
        ? { show: true, size: 7, stroke: colour, fill: colour }
        : { show: false };
      if (s.dash) out.dash = s.dash;
      return out;
    }),
  ];
  // `xLabel: null` leaves the x axis unlabelled (stacked plots label only the bottom one).
  const xLabel = spec.compact ? null : spec.xLabel === undefined ? "t (s)" : spec.xLabel;
  const opts = {
    title: spec.title,
    width: spec.width,
    height: spec.height,
    scales: {
      x: { time: false },
      y: spec.yRange ? { range: spec.yRange } : {},
    },
    series,
    axes: [axis(xLabel, xLabel ? {} : { labelSize: 0, size: 32 }), axis(spec.yLabel, { size: 60 })],
    legend: { show: !spec.compact, live: true },
    cursor: {
      sync: spec.syncKey ? { key: spec.syncKey, setSeries: false } : undefined,
      drag: { x: true, y: false, setScale: !spec.onZoom },
    },
    hooks: {
      drawClear: spec.decor ? [decorHook(spec.decor)] : [],
      setSelect: spec.onZoom
        ? [
            (u) => {
              if (u.select.width < 2) return;
              const min = u.posToVal(u.select.left, "x");
              const max = u.posToVal(u.select.left + u.select.width, "x");
              u.setSelect({ left: 0, width: 0, top: 0, height: 0 }, false);
              spec.onZoom(min, max);
            },
          ]
        : [],
    },
  };
  const plot = new uPlot(opts, spec.data, target);
  if (spec.onReset) plot.over.addEventListener("dblclick", spec.onReset);
  if (spec.name) registry[spec.name] = plot;
  return plot;
}

/** Destroy the named plots (or all) and forget them. */
export function destroyPlots(names = Object.keys(registry)) {
  for (const name of names) {
    registry[name]?.destroy();
    delete registry[name];
  }
}

/** Significant digits for the legend: enough for 0.01 Hz at 400 Hz. */
export function formatNumber(v) {
  if (!Number.isFinite(v)) return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(3);
  return Number(v.toPrecision(6)).toString();
}

/** Width available inside `el`, for sizing plots to their container. */
export function widthOf(el, fallback = 600) {
  const w = el.getBoundingClientRect().width;
  return Math.max(280, Math.floor(w || fallback));
}
