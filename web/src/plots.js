// uPlot wrappers: time-series plots (axis in the display zone, dom.js zoneName), the θx–θy phase portrait (uPlot mode 2) and
// the log-log Allan deviation with confidence bands. Each Plot resizes with its container and
// publishes its point counts in window.__dashboard.plots[name] and data-points on its element.
// The pure parts (point counts, axis ranges, ticks, the Allan columns) are in plot_data.js.

import { dbg } from './state.js';
import { gapBands } from './gaps.js';
import { noteMarks, notesAt, notesTitle } from './notes.js';
import { countPoints, paddedTimeRange, utcTicks, numTicks, equalRange, allanColumns } from './plot_data.js';
import { fmtTime, zoneName } from './dom.js';

export { paddedTimeRange, numTicks };

const uPlot = window.uPlot;

export const COLORS = {
  x: '#1f6fb4',
  y: '#d9480f',
  nominal: '#1b1b1b',
  inner: '#1f6fb4',
  outer: '#d9480f',
  residualInner: '#5aa9e6',
  residualOuter: '#f59f00',
  std: '#2f9e44',
};

const utc = (ts) => uPlot.tzDate(new Date(ts * 1000), zoneName() === 'UTC' ? 'Etc/UTC' : zoneName());

// Time-axis tick labels: utcTicks' layout, in the display zone.
function zoneTicks(u, splits, axisIdx, space, incr) {
  if (zoneName() === 'UTC') return utcTicks(u, splits, axisIdx, space, incr);
  let prevDay = null;
  return splits.map((v) => {
    if (v === null || v === undefined) return '';
    const s = fmtTime(v);
    const day = s.slice(5, 10);
    if (incr >= 86400 * 28) return s.slice(0, 7);
    if (incr >= 86400) return day;
    const time = incr < 60 ? s.slice(11, 19) : s.slice(11, 16);
    const label = day !== prevDay ? `${time}\n${day}` : time;
    prevDay = day;
    return label;
  });
}

/** One uPlot in `container` (an element that is emptied). opts are uPlot options without width;
 *  height defaults to 240 (or `aspect`× the width for square plots). */
export class Plot {
  constructor(container, name, opts, data, { aspect = null } = {}) {
    this.container = container;
    this.name = name;
    this.aspect = aspect;
    this.mode = opts.mode || 1;
    container.classList.add('plot');
    container.dataset.plot = name;
    const width = Math.max(280, Math.floor(container.clientWidth || 600));
    const height = aspect ? Math.round(width * aspect) : (opts.height || 240);
    this.u = new uPlot({ ...opts, width, height }, data, container);
    this.publish(data);
    this.resize = () => {
      const w = Math.max(280, Math.floor(this.container.clientWidth));
      if (Math.abs(w - this.u.width) < 2) return;
      this.u.setSize({ width: w, height: this.aspect ? Math.round(w * this.aspect) : this.u.height });
    };
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(container);
  }

  setData(data, resetScales = true) {
    this.u.setData(data, resetScales);
    this.publish(data);
  }

  publish(data) {
    const counts = countPoints(data, this.mode);
    const total = counts.reduce((a, b) => a + b, 0);
    this.container.dataset.points = String(total);
    dbg.plots[this.name] = {
      points: total,
      series: this.u.series.slice(1).map((s, i) => ({
        label: s.label,
        color: typeof s._stroke === 'string' ? s._stroke : null,
        points: counts[i] || 0,
      })),
      selector: `[data-plot="${this.name}"] canvas`,
      xMax: this.mode === 1 && data[0] && data[0].length ? data[0][data[0].length - 1] : null,
    };
  }

  destroy() {
    this.observer.disconnect();
    this.u.destroy();
    delete dbg.plots[this.name];
  }
}

const line = (label, color, extra = {}) => ({
  label, stroke: color, width: 1.25, points: { show: false }, ...extra,
});

/** Options for a time plot: series [{label, color, width?, dash?, spanGaps?}], y axis label. */
export function timeOptions({ title, yLabel, series, height = 240, syncKey, hooks, cursor = {}, xRange }) {
  return {
    title,
    height,
    tzDate: utc,
    scales: { x: { time: true, ...(xRange ? { range: xRange } : {}) } },
    axes: [
      { stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: zoneTicks, space: 60 },
      { label: yLabel, size: 70, stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: numTicks },
    ],
    series: [
      { label: zoneName(), value: '{YYYY}-{MM}-{DD} {HH}:{mm}:{ss}' },
      ...series.map((s) => line(s.label, s.color, {
        width: s.width || 1.25, dash: s.dash, spanGaps: s.spanGaps || false,
        value: (u, v) => (v === null || v === undefined ? '—' : v.toFixed(s.decimals ?? 4)),
      })),
    ],
    cursor: { ...(syncKey ? { sync: { key: syncKey } } : {}), ...cursor },
    hooks: hooks || {},
    legend: { live: true },
  };
}

/** Join series that have their own time bases into uPlot's aligned form: [[t, y1, y2], [t, y3]]
 *  → [t*, y1*, y2*, y3*] with nulls where a series has no sample at a time. */
export function joinSeries(tables) {
  const nonEmpty = tables.filter((tb) => tb && tb[0] && tb[0].length);
  if (nonEmpty.length === 0) {
    return [[], ...tables.flatMap((tb) => (tb ? tb.slice(1).map(() => []) : [[]]))];
  }
  return uPlot.join(tables.map((tb) => (tb && tb[0] ? tb : [[], []])));
}

// Path through the points in their order (uPlot's linear path assumes x sorted and merges
// points by pixel column, which draws false vertical strokes for a parametric curve).
function xyPath(u, seriesIdx) {
  const s = u.series[seriesIdx];
  const [xs, ys] = u.data[seriesIdx] || [[], []];
  const xk = s.facets[0].scale;
  const yk = s.facets[1].scale;
  const path = new Path2D();
  let pen = false;
  for (let i = 0; i < xs.length; i += 1) {
    const x = xs[i]; const y = ys[i];
    if (x === null || y === null || x === undefined || y === undefined) { pen = false; continue; }
    const px = u.valToPos(x, xk, true);
    const py = u.valToPos(y, yk, true);
    if (pen) path.lineTo(px, py); else path.moveTo(px, py);
    pen = true;
  }
  return { stroke: path, fill: null, clip: null, band: null, gaps: null, flags: 0 };
}

/** θx–θy phase portrait. data: [null, [xs, ys] (measured), [xs, ys] (nominal)]. */
export function phaseOptions() {
  let ranges = { x: [-1, 1], y: [-1, 1] };
  return {
    mode: 2,
    height: 360,
    scales: {
      x: { time: false, auto: true, range: (u) => { ranges = equalRange(u.data); return ranges.x; } },
      y: { auto: true, range: () => ranges.y },
    },
    axes: [
      { label: 'θx (°)', stroke: '#555', grid: { stroke: '#eceff3' } },
      { label: 'θy (°)', size: 64, stroke: '#555', grid: { stroke: '#eceff3' } },
    ],
    series: [
      {},
      { label: 'measured', stroke: COLORS.x, width: 1, paths: xyPath, points: { show: false }, facets: [{ scale: 'x', auto: true }, { scale: 'y', auto: true }] },
      { label: 'nominal (fit)', stroke: COLORS.nominal, width: 1.5, dash: [6, 4], paths: xyPath, points: { show: false }, facets: [{ scale: 'x', auto: true }, { scale: 'y', auto: true }] },
    ],
    cursor: { drag: { x: false, y: false, setScale: false }, points: { show: false } },
    legend: { live: false },
  };
}

/** Allan deviation plot of several curves, each with its interval as a band, labelled with the
 *  curve's confidence (the fit JSON's `confidence`, 0.95).
 *  curves: [{label, color, points: [{tau_s, adev_deg_per_h, ci_low, ci_high}], band?: bool,
 *  confidence?: number, dash?}] → {opts, data}. */
export function allanPlot(curves) {
  const { taus, columns } = allanColumns(curves);
  const series = [{ label: 'τ (s)', value: (u, v) => (v === null || v === undefined ? '—' : `${v} s`) }];
  const data = [taus];
  const bands = [];
  const hidden = [];
  curves.forEach((c, k) => {
    const { adev, lo, hi } = columns[k];
    const fmt = (u, v) => (v === null || v === undefined ? '—' : v.toExponential(3));
    series.push({ label: c.label, stroke: c.color, width: 1.75, dash: c.dash, value: fmt, points: { show: true, size: 4, fill: c.color } });
    data.push(adev);
    if (c.band) {
      const base = data.length;
      const pct = `${+(100 * (Number.isFinite(c.confidence) ? c.confidence : 0.95)).toPrecision(3)} %`;
      series.push({ label: `${c.label} ${pct} low`, stroke: 'transparent', width: 0, points: { show: false }, value: fmt, show: true });
      series.push({ label: `${c.label} ${pct} high`, stroke: 'transparent', width: 0, points: { show: false }, value: fmt, show: true });
      data.push(lo, hi);
      hidden.push(base, base + 1);
      bands.push({ series: [base + 1, base], fill: `${c.color}33` });
    }
  });
  const opts = {
    height: 300,
    hooks: {
      init: [(u) => {
        const rows = u.root.querySelectorAll('.u-legend .u-series');
        for (const i of hidden) if (rows[i]) rows[i].style.display = 'none';
      }],
    },
    scales: { x: { time: false, distr: 3 }, y: { distr: 3 } },
    axes: [
      { label: 'τ (s)', stroke: '#555', grid: { stroke: '#eceff3' }, values: (u, v) => v.map(fmtTick) },
      { label: 'Allan deviation (°/h)', size: 72, stroke: '#555', grid: { stroke: '#eceff3' }, values: (u, v) => v.map(fmtTick) },
    ],
    series,
    bands,
    legend: { live: true },
  };
  return { opts, data };
}

function fmtTick(v) {
  if (v === null || v === undefined) return '';
  if (v >= 1e-2 && v < 1e5) return String(+v.toPrecision(3));
  return v.toExponential(0);
}

/** A uPlot drawClear hook shading a run's holes (getGaps() → [{from, to}], Unix s) across the
 *  plot area, under the series. Every visible hole is at least a pixel wide. */
export function gapBandsHook(getGaps, color = 'rgba(217, 72, 15, 0.16)') {
  return (u) => {
    const gaps = getGaps();
    if (!gaps || !gaps.length) return;
    const { min, max } = u.scales.x;
    const bands = gapBands(gaps, min, max, (v) => u.valToPos(v, 'x', true), 1);
    if (!bands.length) return;
    const { ctx, bbox } = u;
    ctx.save();
    ctx.fillStyle = color;
    for (const [x0, w] of bands) ctx.fillRect(x0, bbox.top, w, bbox.height);
    ctx.restore();
  };
}

/** uPlot hooks marking `getNotes()` ([{t_from_s, t_to_s, text, author}], see notes.js) on a
 *  time plot: a line for an instant, a band for a range, drawn over the series; the notes
 *  under the cursor become the plot's hover title. Merge into timeOptions' hooks. */
export function notesHooks(getNotes, color = 'rgba(111, 66, 193, 0.85)', band = 'rgba(111, 66, 193, 0.12)') {
  let marks = []; // CSS pixels from the plot area's left edge
  return {
    draw: [(u) => {
      const { min, max } = u.scales.x;
      marks = noteMarks(getNotes() || [], min, max, (v) => u.valToPos(v, 'x'), 2);
      u.over.dataset.notes = String(marks.length);
      if (!marks.length) return;
      const ratio = uPlot.pxRatio || window.devicePixelRatio || 1;
      const { ctx, bbox } = u;
      ctx.save();
      for (const m of marks) {
        ctx.fillStyle = m.w > 2 ? band : color;
        ctx.fillRect(bbox.left + m.x0 * ratio, bbox.top, m.w * ratio, bbox.height);
      }
      ctx.restore();
    }],
    setCursor: [(u) => {
      const hit = u.cursor.left >= 0 ? notesAt(marks, u.cursor.left) : [];
      u.over.title = hit.length ? notesTitle(hit) : '';
    }],
  };
}

/** Hooks objects merged: {draw: [a, b], ...}. */
export function mergeHooks(...all) {
  const out = {};
  for (const hooks of all) {
    for (const [k, fns] of Object.entries(hooks || {})) out[k] = [...(out[k] || []), ...fns];
  }
  return out;
}
