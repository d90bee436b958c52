// A study's plots, drawn as SVG by the page itself: one parameter as a scatter of the chosen
// metric (points coloured pass/fail, the verdict's limit drawn), two as a heatmap (pass/fail
// border outlined, the boundary curve overlaid, a colour scale with units), three or more as
// parallel coordinates with brushing. Every mark is a member: hover or focus shows its
// values, click or Enter opens it.

import { h, nextId } from "./dom.js";
import { cssVar, formatNumber, widthOf } from "./plots.js";

const NS = "http://www.w3.org/2000/svg";
/** The brushed axis to focus again once parallel coordinates are redrawn (keyboard brushing). */
let refocus = null;
const MARGIN = { left: 78, right: 24, top: 14, bottom: 46 };
/** A sequential ramp (viridis' ends and middle), readable on both schemes. */
const RAMP = [
  [68, 1, 84],
  [59, 82, 139],
  [33, 145, 140],
  [94, 201, 98],
  [253, 231, 37],
];

/** An SVG element, as `h` builds HTML ones. */
function s(tag, attrs = {}, ...children) {
  const el = document.createElementNS(NS, tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (key === "dataset") Object.assign(el.dataset, value);
    else el.setAttribute(key, value);
  }
  for (const child of children.flat()) if (child !== null && child !== undefined && child !== false) el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  return el;
}

/** A member's value of a parameter path, a metric or a `<verdict>_margin`. */
export function valueOf(member, key) {
  if (key in (member.parameters || {})) return member.parameters[key];
  const verdict = key.endsWith("_margin") && member.verdicts?.find((v) => v.name === key.slice(0, -"_margin".length));
  if (verdict) return verdict.worst_margin;
  return member.metrics?.[key];
}

/** `true`/`false` once judged by `verdict`, `null` before (or when its run failed). */
export function passedOf(member, verdict) {
  const v = member.verdicts?.find((x) => x.name === verdict);
  return v ? v.passed : null;
}

const judged = (p) => (p === true ? "pass" : p === false ? "fail" : "unjudged");

/** A linear or log scale from `domain` onto `range`, with `invert` and `ticks`. */
function scale([lo, hi], [a, b], log) {
  if (!(hi > lo)) [lo, hi] = lo === 0 ? [-1, 1] : [lo - Math.abs(lo) * 0.1, hi + Math.abs(hi) * 0.1];
  const f = log ? Math.log10 : (x) => x;
  const [flo, fhi] = [f(lo), f(hi)];
  const map = (x) => a + ((f(x) - flo) / (fhi - flo)) * (b - a);
  map.invert = (p) => {
    const t = flo + ((p - a) / (b - a)) * (fhi - flo);
    return log ? 10 ** t : t;
  };
  map.ticks = () => {
    if (log && fhi - flo >= 1) {
      const out = [];
      for (let e = Math.ceil(flo); e <= Math.floor(fhi); e++) out.push(10 ** e);
      return out;
    }
    const step = niceStep((hi - lo) / 5);
    const out = [];
    for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(Number(t.toPrecision(12)));
    return out;
  };
  return map;
}

function niceStep(raw) {
  const p = 10 ** Math.floor(Math.log10(raw));
  const m = raw / p;
  return (m < 1.5 ? 1 : m < 3 ? 2 : m < 7 ? 5 : 10) * p;
}

const extent = (values) => [Math.min(...values), Math.max(...values)];
const numbers = (values) => values.filter((v) => typeof v === "number" && Number.isFinite(v));

/** The colour of `t` in [0, 1] on the ramp. */
export function rampColour(t) {
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(x));
  const f = x - i;
  const c = RAMP[i].map((v, k) => Math.round(v + (RAMP[i + 1][k] - v) * f));
  return `rgb(${c.join(",")})`;
}

function axisBottom(svg, x, y0, label) {
  const g = s("g", { class: "axis axis-x" });
  for (const t of x.ticks()) g.append(s("line", { x1: x(t), x2: x(t), y1: y0, y2: y0 + 5 }), s("text", { x: x(t), y: y0 + 17, "text-anchor": "middle" }, formatNumber(t)));
  g.append(s("text", { class: "axis-label", x: (MARGIN.left + Number(svg.getAttribute("width")) - MARGIN.right) / 2, y: y0 + 36, "text-anchor": "middle" }, label));
  svg.append(g);
}

function axisLeft(svg, y, x0, label, height) {
  const g = s("g", { class: "axis axis-y" });
  for (const t of y.ticks()) g.append(s("line", { x1: x0 - 5, x2: x0, y1: y(t), y2: y(t) }), s("text", { x: x0 - 8, y: y(t) + 4, "text-anchor": "end" }, formatNumber(t)));
  const mid = (MARGIN.top + height - MARGIN.bottom) / 2;
  g.append(s("text", { class: "axis-label", x: 14, y: mid, "text-anchor": "middle", transform: `rotate(-90 14 ${mid})` }, label));
  svg.append(g);
}

/**
 * What every plot shares: the member marks' hover/focus readout and click/Enter to open.
 * `describe(member)` is the readout's text.
 */
function markEvents(mark, member, { describe, onOpen, readout }) {
  const text = describe(member);
  mark.setAttribute("tabindex", "0");
  mark.setAttribute("role", "button");
  mark.setAttribute("aria-label", text);
  mark.append(s("title", {}, text));
  const show = () => (readout.textContent = text);
  mark.addEventListener("pointerenter", show);
  mark.addEventListener("focus", show);
  mark.addEventListener("click", () => onOpen(member));
  mark.addEventListener("keydown", (e) => {
    if (e.key === "Enter" || e.key === " ") {
      e.preventDefault();
      onOpen(member);
    }
  });
}

function frame(target, height, caption) {
  const width = widthOf(target, 900);
  const svg = s("svg", { class: "study-plot", width, height, viewBox: `0 0 ${width} ${height}`, role: "group", "aria-label": caption });
  const readout = h("p", { class: "hint study-readout", role: "status", "aria-live": "polite" }, "Hover or focus a member to read its values; click or Enter opens it.");
  target.replaceChildren(svg, readout);
  return { svg, width, readout };
}

/**
 * One parameter: `metric` against `param`, points coloured by `verdict`; a margin's limit
 * (0) drawn, the boundary's brackets shaded. `spec` = {members, param, metric, metricLabel,
 * verdict, logX, brackets: [[pass, fail]], describe, onOpen}.
 */
export function scatterPlot(target, spec) {
  const height = 340;
  const { svg, width, readout } = frame(target, height, `${spec.metricLabel} against ${spec.param}`);
  const members = spec.members.filter((m) => Number.isFinite(valueOf(m, spec.param)) && Number.isFinite(valueOf(m, spec.metric)));
  const isMargin = spec.metric.endsWith("_margin");
  const xs = numbers(spec.members.map((m) => valueOf(m, spec.param)));
  const ys = numbers(members.map((m) => valueOf(m, spec.metric)));
  if (isMargin) ys.push(0);
  const logX = spec.logX && xs.every((v) => v > 0);
  const x = scale(xs.length ? extent(xs) : [0, 1], [MARGIN.left, width - MARGIN.right], logX);
  const y = scale(ys.length ? extent(ys) : [0, 1], [height - MARGIN.bottom, MARGIN.top], false);
  for (const [pass, fail] of spec.brackets || []) {
    const [a, b] = [x(Math.min(pass, fail)), x(Math.max(pass, fail))];
    svg.append(s("rect", { class: "bracket-band", x: a, y: MARGIN.top, width: Math.max(2, b - a), height: height - MARGIN.top - MARGIN.bottom }));
  }
  axisBottom(svg, x, height - MARGIN.bottom, `${spec.paramLabel}${logX ? " — log scale" : ""}`);
  axisLeft(svg, y, MARGIN.left, spec.metricLabel, height);
  if (isMargin) {
    svg.append(s("line", { class: "limit-line", x1: MARGIN.left, x2: width - MARGIN.right, y1: y(0), y2: y(0) }), s("text", { class: "limit-label", x: width - MARGIN.right - 4, y: y(0) - 5, "text-anchor": "end" }, `${spec.verdict} limit (margin 0)`));
  }
  const points = s("g", { class: "marks" });
  // Members whose run failed (no metric) sit on the x axis, marked as failed.
  for (const m of spec.members.filter((m) => Number.isFinite(valueOf(m, spec.param)) && !members.includes(m) && m.status === "failed")) {
    const mark = s("rect", { class: "member-point fail run-failed", x: x(valueOf(m, spec.param)) - 4, y: height - MARGIN.bottom - 10, width: 8, height: 8, dataset: { index: m.index } });
    markEvents(mark, m, { ...spec, readout });
    points.append(mark);
  }
  for (const m of members) {
    const mark = s("circle", { class: `member-point ${judged(passedOf(m, spec.verdict))}`, cx: x(valueOf(m, spec.param)), cy: y(valueOf(m, spec.metric)), r: 5, dataset: { index: m.index } });
    markEvents(mark, m, { ...spec, readout });
    points.append(mark);
  }
  svg.append(points);
}

/**
 * Two parameters: a heatmap of `metric` over `x` × `y`. Members on a grid are cells (the
 * edges between a passing and a failing cell outlined); scattered members are dots on
 * continuous axes, with the boundary curve (`curve`: [{across, pass, fail}]) overlaid.
 * `spec` = {members, x, y, xLabel, yLabel, metric, metricLabel, unit, verdict, logX, logY, curve, describe, onOpen}.
 */
export function heatmapPlot(target, spec) {
  const height = 380;
  const legendWidth = 70;
  const { svg, width, readout } = frame(target, height, `${spec.metricLabel} over ${spec.x} and ${spec.y}`);
  const right = width - MARGIN.right - legendWidth;
  const withBoth = spec.members.filter((m) => valueOf(m, spec.x) !== undefined && valueOf(m, spec.y) !== undefined);
  const colours = numbers(withBoth.map((m) => valueOf(m, spec.metric)));
  const [cmin, cmax] = colours.length ? extent(colours) : [0, 1];
  const colourOf = (m) => {
    const v = valueOf(m, spec.metric);
    return Number.isFinite(v) ? rampColour(cmax > cmin ? (v - cmin) / (cmax - cmin) : 0.5) : cssVar("--surface-2");
  };
  const key = (v) => JSON.stringify(v);
  const xsDistinct = [...new Map(withBoth.map((m) => [key(valueOf(m, spec.x)), valueOf(m, spec.x)])).values()].sort((a, b) => a - b);
  const ysDistinct = [...new Map(withBoth.map((m) => [key(valueOf(m, spec.y)), valueOf(m, spec.y)])).values()].sort((a, b) => a - b);
  const onGrid = !spec.curve?.length && xsDistinct.length * ysDistinct.length <= 4 * withBoth.length;
  const marks = s("g", { class: "marks" });
  svg.dataset.layout = onGrid ? "cells" : "dots";
  if (onGrid) {
    const cw = (right - MARGIN.left) / xsDistinct.length;
    const ch = (height - MARGIN.bottom - MARGIN.top) / ysDistinct.length;
    const ix = new Map(xsDistinct.map((v, i) => [key(v), i]));
    const iy = new Map(ysDistinct.map((v, i) => [key(v), i]));
    const at = new Map();
    for (const m of withBoth) {
      const [i, j] = [ix.get(key(valueOf(m, spec.x))), iy.get(key(valueOf(m, spec.y)))];
      at.set(`${i},${j}`, m);
      const cell = s("rect", { class: `member-cell ${judged(passedOf(m, spec.verdict))}`, x: MARGIN.left + i * cw, y: height - MARGIN.bottom - (j + 1) * ch, width: cw, height: ch, fill: colourOf(m), dataset: { index: m.index } });
      markEvents(cell, m, { ...spec, readout });
      marks.append(cell);
    }
    svg.append(marks);
    // The pass/fail border: every edge between two judged neighbours that disagree.
    const border = s("g", { class: "pf-border" });
    for (const [place, m] of at) {
      const [i, j] = place.split(",").map(Number);
      const here = passedOf(m, spec.verdict);
      const xr = MARGIN.left + (i + 1) * cw;
      const yt = height - MARGIN.bottom - (j + 1) * ch;
      const east = at.get(`${i + 1},${j}`);
      const north = at.get(`${i},${j + 1}`);
      if (east && here !== null && passedOf(east, spec.verdict) !== null && passedOf(east, spec.verdict) !== here) border.append(s("line", { x1: xr, x2: xr, y1: yt, y2: yt + ch }));
      if (north && here !== null && passedOf(north, spec.verdict) !== null && passedOf(north, spec.verdict) !== here) border.append(s("line", { x1: xr - cw, x2: xr, y1: yt, y2: yt }));
    }
    svg.append(border);
    const ticks = (values, n) => values.filter((_, i) => i % Math.ceil(values.length / n) === 0);
    const gx = s("g", { class: "axis axis-x" });
    for (const v of ticks(xsDistinct, 8)) gx.append(s("text", { x: MARGIN.left + (ix.get(key(v)) + 0.5) * cw, y: height - MARGIN.bottom + 16, "text-anchor": "middle" }, formatNumber(v)));
    gx.append(s("text", { class: "axis-label", x: (MARGIN.left + right) / 2, y: height - MARGIN.bottom + 36, "text-anchor": "middle" }, spec.xLabel));
    const gy = s("g", { class: "axis axis-y" });
    for (const v of ticks(ysDistinct, 8)) gy.append(s("text", { x: MARGIN.left - 6, y: height - MARGIN.bottom - (iy.get(key(v)) + 0.5) * ch + 4, "text-anchor": "end" }, formatNumber(v)));
    const mid = (MARGIN.top + height - MARGIN.bottom) / 2;
    gy.append(s("text", { class: "axis-label", x: 14, y: mid, "text-anchor": "middle", transform: `rotate(-90 14 ${mid})` }, spec.yLabel));
    svg.append(gx, gy);
  } else {
    const xv = numbers(withBoth.map((m) => valueOf(m, spec.x)));
    const yv = numbers(withBoth.map((m) => valueOf(m, spec.y)));
    for (const c of spec.curve || []) xv.push(...numbers([c.pass, c.fail]));
    const logX = spec.logX && xv.every((v) => v > 0);
    const logY = spec.logY && yv.every((v) => v > 0);
    const x = scale(xv.length ? extent(xv) : [0, 1], [MARGIN.left, right], logX);
    const y = scale(yv.length ? extent(yv) : [0, 1], [height - MARGIN.bottom, MARGIN.top], logY);
    axisBottom(svg, x, height - MARGIN.bottom, `${spec.xLabel}${logX ? " — log scale" : ""}`);
    axisLeft(svg, y, MARGIN.left, `${spec.yLabel}${logY ? " — log scale" : ""}`, height);
    for (const m of withBoth) {
      if (!Number.isFinite(valueOf(m, spec.x)) || !Number.isFinite(valueOf(m, spec.y))) continue;
      const dot = s("circle", { class: `member-dot ${judged(passedOf(m, spec.verdict))}`, cx: x(valueOf(m, spec.x)), cy: y(valueOf(m, spec.y)), r: 6, fill: colourOf(m), dataset: { index: m.index } });
      markEvents(dot, m, { ...spec, readout });
      marks.append(dot);
    }
    svg.append(marks);
    const curve = (spec.curve || []).filter((c) => Number.isFinite(c.pass) && Number.isFinite(c.fail) && Number.isFinite(c.across));
    if (curve.length) {
      const g = s("g", { class: "boundary-curve" });
      const mid = (c) => [x((c.pass + c.fail) / 2), y(c.across)];
      g.append(s("polyline", { points: curve.map((c) => mid(c).join(",")).join(" ") }));
      for (const c of curve) g.append(s("line", { class: "bracket", x1: x(c.pass), x2: x(c.fail), y1: y(c.across), y2: y(c.across) }));
      svg.append(g);
    }
  }
  // The colour scale, with the metric's unit.
  const gradient = nextId("ramp");
  const top = MARGIN.top + 8;
  const bottom = height - MARGIN.bottom - 8;
  const lx = width - MARGIN.right - legendWidth + 24;
  svg.append(
    s("defs", {}, s("linearGradient", { id: gradient, x1: "0", x2: "0", y1: "1", y2: "0" }, ...RAMP.map((_, i) => s("stop", { offset: `${(i / (RAMP.length - 1)) * 100}%`, "stop-color": rampColour(i / (RAMP.length - 1)) })))),
    s(
      "g",
      { class: "colour-scale", "aria-label": `colour scale: ${spec.metricLabel} from ${formatNumber(cmin)} to ${formatNumber(cmax)} ${spec.unit || ""}` },
      s("rect", { x: lx, y: top, width: 14, height: bottom - top, fill: `url(#${gradient})` }),
      s("text", { x: lx + 18, y: top + 4 }, formatNumber(cmax)),
      s("text", { x: lx + 18, y: bottom + 4 }, formatNumber(cmin)),
      s("text", { class: "axis-label", x: lx + 7, y: bottom + 22, "text-anchor": "middle" }, spec.unit || "(no unit)"),
    ),
  );
}

/**
 * Three or more parameters: one axis each (and the metric's), one line per member coloured
 * pass/fail. Dragging along an axis brushes a range; a click on it clears that axis'
 * brush. `brushes` (path → [lo, hi]) is kept by the caller, told by `onBrush(brushes)`.
 * `spec` = {members, axes: [{path, label, log}], verdict, brushes, onBrush, describe, onOpen}.
 */
export function parallelPlot(target, spec) {
  const height = 380;
  const { svg, width, readout } = frame(target, height, `parallel coordinates of ${spec.axes.map((a) => a.path).join(", ")}`);
  const gap = (width - MARGIN.left - MARGIN.right) / Math.max(1, spec.axes.length - 1);
  const [top, bottom] = [MARGIN.top + 8, height - MARGIN.bottom];
  const scales = spec.axes.map((a) => {
    const values = numbers(spec.members.map((m) => valueOf(m, a.path)));
    return scale(values.length ? extent(values) : [0, 1], [bottom, top], a.log && values.every((v) => v > 0));
  });
  const xAt = (i) => MARGIN.left + i * gap;
  const inBrushes = (m) => spec.axes.every((a) => {
    const b = spec.brushes[a.path];
    const v = valueOf(m, a.path);
    return !b || (Number.isFinite(v) && v >= b[0] && v <= b[1]);
  });
  const lines = s("g", { class: "marks" });
  for (const m of spec.members) {
    const points = spec.axes.map((a, i) => [xAt(i), scales[i](valueOf(m, a.path))]).filter(([, y]) => Number.isFinite(y));
    if (points.length < 2) continue;
    const line = s("polyline", { class: `member-line ${judged(passedOf(m, spec.verdict))}${inBrushes(m) ? "" : " dimmed"}`, points: points.map((p) => p.join(",")).join(" "), dataset: { index: m.index } });
    markEvents(line, m, { ...spec, readout });
    lines.append(line);
  }
  svg.append(lines);
  spec.axes.forEach((a, i) => {
    const y = scales[i];
    const g = s("g", { class: "pc-axis", dataset: { path: a.path } });
    g.append(s("line", { x1: xAt(i), x2: xAt(i), y1: top, y2: bottom }));
    for (const t of y.ticks()) g.append(s("text", { x: xAt(i) - 6, y: y(t) + 4, "text-anchor": "end" }, formatNumber(t)));
    g.append(s("text", { class: "axis-label", x: xAt(i), y: bottom + 18 + (i % 2) * 14, "text-anchor": i === 0 ? "start" : i === spec.axes.length - 1 ? "end" : "middle" }, a.label));
    const b = spec.brushes[a.path];
    const brush = s("rect", { class: "brush", x: xAt(i) - 9, width: 18, y: b ? y(b[1]) : 0, height: b ? Math.max(2, y(b[0]) - y(b[1])) : 0, hidden: !b, dataset: b ? { low: b[0], high: b[1] } : {} });
    // The hit area along the axis: a drag brushes, a click clears.
    const hit = s("rect", { class: "brush-area", x: xAt(i) - 14, width: 28, y: top, height: bottom - top, tabindex: "0", role: "slider", dataset: { path: a.path }, "aria-label": `brush ${a.label}: ↑ raises its low end, ↓ lowers its high end (with Shift the other way), Escape clears`, "aria-valuetext": b ? `${formatNumber(b[0])} to ${formatNumber(b[1])}` : "all" });
    // By keyboard: each arrow moves one end of the brush by a twentieth of the axis.
    hit.addEventListener("keydown", (e) => {
      const step = (bottom - top) / 20;
      let [high, low] = b ? [y(b[1]), y(b[0])] : [top, bottom];
      if (e.key === "ArrowUp") e.shiftKey ? (high -= step) : (low -= step);
      else if (e.key === "ArrowDown") e.shiftKey ? (low += step) : (high += step);
      else if (e.key !== "Escape") return;
      e.preventDefault();
      [high, low] = [Math.max(top, high), Math.min(bottom, low)];
      const next = { ...spec.brushes };
      if (e.key === "Escape") delete next[a.path];
      else if (low - high >= 2) next[a.path] = [Math.min(y.invert(low), y.invert(high)), Math.max(y.invert(low), y.invert(high))];
      else return;
      refocus = a.path;
      spec.onBrush(next);
    });
    let from = null;
    const posY = (e) => Math.min(bottom, Math.max(top, e.clientY - svg.getBoundingClientRect().top));
    hit.addEventListener("pointerdown", (e) => {
      from = posY(e);
      hit.setPointerCapture?.(e.pointerId);
      e.preventDefault();
    });
    hit.addEventListener("pointermove", (e) => {
      if (from === null) return;
      const to = posY(e);
      brush.removeAttribute("hidden");
      brush.setAttribute("y", Math.min(from, to));
      brush.setAttribute("height", Math.max(2, Math.abs(to - from)));
    });
    hit.addEventListener("pointerup", (e) => {
      if (from === null) return;
      const to = posY(e);
      const next = { ...spec.brushes };
      if (Math.abs(to - from) < 3) delete next[a.path];
      else {
        const [v1, v2] = [y.invert(from), y.invert(to)];
        next[a.path] = [Math.min(v1, v2), Math.max(v1, v2)];
      }
      from = null;
      spec.onBrush(next);
    });
    g.append(brush, hit);
    svg.append(g);
  });
  if (refocus) target.querySelector(`.brush-area[data-path="${CSS.escape(refocus)}"]`)?.focus();
  refocus = null;
}
