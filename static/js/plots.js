// uPlot charts of the UI: a joint's tracking error inside its ±φ(t) band, and lines
// (torques, references). Plot boxes have fixed heights and only change width when
// their container does, so streaming data never moves the page.

import uPlot from "../vendor/uplot/uPlot.esm.js";
import { formatNumber } from "./i18n.js";

const AXIS = { stroke: "#334155", grid: { stroke: "#e2e8f0", width: 1 }, ticks: { size: 4 } };
const FONT = "12px system-ui, sans-serif";

function axes(yUnit, ySize) {
  return [
    { ...AXIS, font: FONT, size: 30, values: (u, ticks) => tickLabels(ticks, " s") },
    { ...AXIS, font: FONT, size: ySize, space: 18, values: (u, ticks) => tickLabels(ticks, yUnit) },
  ];
}

// Tick labels with as many decimals as the step between ticks needs (0.25 → 2), the
// same for all of an axis: never "1e-4°", never "-0.0" (a negative zero reads "0").
export function tickLabels(ticks, unit = "") {
  const step = ticks.length > 1 ? Math.abs(ticks[1] - ticks[0]) : 1;
  let digits = 0;
  while (digits < 6 && Math.abs(Math.round(step * 10 ** digits) - step * 10 ** digits) > 1e-6 * 10 ** digits) digits++;
  return ticks.map((t) => {
    const s = Number(t).toFixed(digits);
    return `${Number(s) === 0 ? "0" : formatNumber(Number(s), digits)}${unit}`; // "0", never "-0.0" or "0.00"
  });
}

// A live window: the x range is the last `seconds` of data (or the first `seconds`).
function windowRange(seconds) {
  return (u, min, max) => {
    if (min === null || max === null) return [0, seconds];
    const end = Math.max(max, min + seconds);
    return [end - seconds, end];
  };
}

// Symmetric about 0, covering the band and the error (never a zero-height range).
function symmetric(u, min, max) {
  // at least ±0.01 (0.01°: below it an error is noise), so ticks stay readable
  const m = Math.max(Math.abs(min ?? 0), Math.abs(max ?? 0), 0.01) * 1.15;
  return [-m, m];
}

// Vertical lines at a session's events (a uPlot plugin): `marks()` gives
// [{t, safety}] (session time [s]; timeline.js eventMarks) and is read at every draw, so
// a live list may change. Safety stops (fault, e-stop, abort) are solid red, assistance
// changes dashed blue, the others dashed grey. The plot's root element tells how many
// are in view (data-markers; assistance changes among them: data-assistance-markers).
export const MARK_SAFETY = "#b91c1c";
export const MARK_OTHER = "rgba(51,65,85,0.75)";
export const MARK_ASSIST = "#1d4ed8"; // an assistance change: dashed blue

export function markerPlugin(marks) {
  return {
    hooks: {
      draw: [
        (u) => {
          const list = (marks && marks()) || [];
          const { left, top, width, height } = u.bbox;
          const ctx = u.ctx;
          const px = window.devicePixelRatio || 1;
          let shown = 0;
          let assists = 0;
          ctx.save();
          for (const m of list) {
            if (typeof m.t !== "number") continue;
            const x = Math.round(u.valToPos(m.t, "x", true));
            if (!Number.isFinite(x) || x < left || x > left + width) continue;
            shown += 1;
            if (m.kind === "assistance") assists += 1;
            ctx.strokeStyle = m.safety ? MARK_SAFETY : m.kind === "assistance" ? MARK_ASSIST : MARK_OTHER;
            ctx.lineWidth = (m.safety ? 2 : 1) * px;
            ctx.setLineDash(m.safety ? [] : [3 * px, 3 * px]);
            ctx.beginPath();
            ctx.moveTo(x, top);
            ctx.lineTo(x, top + height);
            ctx.stroke();
          }
          ctx.restore();
          u.root.dataset.markers = String(shown);
          u.root.dataset.assistanceMarkers = String(assists);
        },
      ],
    },
  };
}

const plugins = (marks) => (marks ? [markerPlugin(marks)] : []);

// Series: x, e, +φ, −φ; the band between +φ and −φ is filled.
export function bandOptions({ title, colour = "#1f5fbf", unit = "°", live = 0, height = 150, marks = null }) {
  return {
    title,
    plugins: plugins(marks),
    width: 300,
    height,
    legend: { show: false },
    cursor: live ? { show: false, drag: { x: false, y: false } } : { drag: { x: true, y: false } },
    scales: {
      x: { time: false, ...(live ? { range: windowRange(live) } : {}) },
      y: { range: symmetric },
    },
    axes: axes(unit, 56),
    series: [
      {},
      { label: "e", stroke: colour, width: 1.5, spanGaps: false },
      { label: "+φ", stroke: "rgba(100,116,139,0.9)", width: 1, dash: [4, 3] },
      { label: "−φ", stroke: "rgba(100,116,139,0.9)", width: 1, dash: [4, 3] },
    ],
    bands: [{ series: [2, 3], fill: "rgba(100,116,139,0.16)" }],
  };
}

export function linesOptions({ title, labels, colours, unit = "", live = 0, height = 200, marks = null }) {
  return {
    title,
    plugins: plugins(marks),
    width: 300,
    height,
    legend: { show: !live, live: false },
    cursor: live ? { show: false, drag: { x: false, y: false } } : { drag: { x: true, y: false } },
    scales: { x: { time: false, ...(live ? { range: windowRange(live) } : {}) } },
    axes: axes(unit, 60),
    series: [
      {},
      ...labels.map((label, i) => ({ label, stroke: colours[i % colours.length], width: 1.5 })),
    ],
  };
}

// Make a uPlot in `box`, as wide as the box (re-sized only when the box's width
// changes). Returns {plot, destroy}.
export function makePlot(box, opts, data) {
  const width = Math.max(200, Math.floor(box.clientWidth || 300));
  const plot = new uPlot({ ...opts, width }, data, box);
  let last = width;
  const observer = new ResizeObserver(() => {
    const w = Math.max(200, Math.floor(box.clientWidth));
    if (w !== last) {
      last = w;
      plot.setSize({ width: w, height: opts.height });
    }
  });
  observer.observe(box);
  return {
    plot,
    destroy() {
      observer.disconnect();
      plot.destroy();
    },
  };
}

// A fixed-size ring of rows for a live plot: push(row) keeps the last `capacity`.
export class Ring {
  constructor(width, capacity) {
    this.width = width;
    this.capacity = capacity;
    this.cols = Array.from({ length: width }, () => new Float64Array(capacity));
    this.start = 0;
    this.size = 0;
  }

  push(values) {
    const i = (this.start + this.size) % this.capacity;
    for (let c = 0; c < this.width; c++) {
      const v = values[c];
      this.cols[c][i] = v === null || v === undefined ? Number.NaN : v;
    }
    if (this.size < this.capacity) this.size += 1;
    else this.start = (this.start + 1) % this.capacity;
  }

  clear() {
    this.start = 0;
    this.size = 0;
  }

  // Column c in time order, as a plain array (NaN → null, which uPlot draws as a gap).
  column(c, map = null) {
    const out = new Array(this.size);
    const col = this.cols[c];
    for (let k = 0; k < this.size; k++) {
      const v = col[(this.start + k) % this.capacity];
      out[k] = Number.isNaN(v) ? null : map ? map(v) : v;
    }
    return out;
  }
}
