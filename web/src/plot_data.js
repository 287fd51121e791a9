// The pure parts of the plots (web/src/plots.js): point counts, axis ranges, tick labels and
// the columns of the Allan deviation plot. No DOM, no uPlot, so node can test them
// (tests/web/plot_data_test.mjs).

/** Non-null points of each series of uPlot data: mode 1 (aligned [x, y1, y2…]) counts the
 *  values that are not null/undefined; mode 2 ([null, [xs, ys]…]) the length of each xs. */
export function countPoints(data, mode) {
  const counts = [];
  if (mode === 2) {
    for (let i = 1; i < data.length; i += 1) counts.push(data[i] && data[i][0] ? data[i][0].length : 0);
    return counts;
  }
  for (let i = 1; i < data.length; i += 1) {
    let n = 0;
    const s = data[i] || [];
    for (let j = 0; j < s.length; j += 1) if (s[j] !== null && s[j] !== undefined) n += 1;
    counts.push(n);
  }
  return counts;
}

/** x range for a few sparse points: the data's span with 5 % padding, ±1 day around a single
 *  point. Computed from the data (uPlot widens a single time point by 86 400 000 s), so the plot
 *  using it should not zoom. */
export function paddedTimeRange(u) {
  const t = (u.data[0] || []).filter((v) => Number.isFinite(v));
  if (t.length === 0) return [0, 86400];
  const min = t[0];
  const max = t[t.length - 1];
  const pad = max > min ? (max - min) * 0.05 : 86400;
  return [min - pad, max + pad];
}

// Time-axis tick labels in UTC, 24 h: 'HH:mm' with the date under the first tick of each day;
// dates alone when ticks are a day or more apart.
export function utcTicks(u, splits, axisIdx, space, incr) {
  let prevDay = null;
  return splits.map((v) => {
    if (v === null || v === undefined) return '';
    const iso = new Date(v * 1000).toISOString();
    const day = iso.slice(5, 10);
    if (incr >= 86400 * 28) return iso.slice(0, 7);
    if (incr >= 86400) return day;
    const time = incr < 60 ? iso.slice(11, 19) : iso.slice(11, 16);
    const label = day !== prevDay ? `${time}\n${day}` : time;
    prevDay = day;
    return label;
  });
}

// Value-axis tick labels with as many decimals as the tick step needs; scientific for tiny or
// huge magnitudes (drift coefficients are ~1e-5 /h).
export function numTicks(u, splits, axisIdx, space, incr) {
  const vals = splits.filter((v) => v !== null && v !== undefined);
  const mag = vals.reduce((m, v) => Math.max(m, Math.abs(v)), 0);
  const step = incr > 0 ? incr : mag || 1;
  if (mag > 0 && (mag < 1e-3 || mag >= 1e6)) {
    const d = Math.max(0, Math.min(6, Math.floor(Math.log10(mag)) - Math.floor(Math.log10(step))));
    return splits.map((v) => (v === null || v === undefined ? '' : v === 0 ? '0' : v.toExponential(d)));
  }
  const dec = Math.max(0, Math.min(8, -Math.floor(Math.log10(step) + 1e-9)));
  return splits.map((v) => (v === null || v === undefined ? '' : v.toFixed(dec)));
}

/** Ranges of the phase portrait (mode-2 data [null, [xs, ys]…]): the same span on both axes
 *  (the portrait is square), centred on the finite points, 8 % wider than the larger span (at
 *  least 1e-6); [-1, 1] on both without a finite point. */
export function equalRange(data) {
  let xmin = Infinity; let xmax = -Infinity; let ymin = Infinity; let ymax = -Infinity;
  for (let i = 1; i < data.length; i += 1) {
    const [xs, ys] = data[i] || [[], []];
    for (let j = 0; j < xs.length; j += 1) {
      const x = xs[j]; const y = ys[j];
      if (x === null || y === null || !Number.isFinite(x) || !Number.isFinite(y)) continue;
      if (x < xmin) xmin = x; if (x > xmax) xmax = x;
      if (y < ymin) ymin = y; if (y > ymax) ymax = y;
    }
  }
  if (!Number.isFinite(xmin)) return { x: [-1, 1], y: [-1, 1] };
  const span = Math.max(xmax - xmin, ymax - ymin, 1e-6) * 1.08;
  const cx = (xmin + xmax) / 2; const cy = (ymin + ymax) / 2;
  return { x: [cx - span / 2, cx + span / 2], y: [cy - span / 2, cy + span / 2] };
}

/** The columns of the log-log Allan plot: taus, the sorted union of every curve's positive
 *  finite tau_s; for each curve adev/lo/hi aligned to taus, null where the curve has no point
 *  and where a value is not positive and finite (a log axis cannot show it).
 *  curves: [{points: [{tau_s, adev_deg_per_h, ci_low, ci_high}]}] → {taus, columns: [{adev, lo, hi}]}. */
export function allanColumns(curves) {
  const taus = [...new Set(curves.flatMap((c) => c.points.map((p) => p.tau_s)))]
    .filter((t) => Number.isFinite(t) && t > 0).sort((a, b) => a - b);
  const index = new Map(taus.map((t, i) => [t, i]));
  const col = () => taus.map(() => null);
  const pos = (v) => (Number.isFinite(v) && v > 0 ? v : null);
  const columns = curves.map((c) => {
    const adev = col(); const lo = col(); const hi = col();
    for (const p of c.points) {
      const i = index.get(p.tau_s);
      if (i === undefined) continue;
      adev[i] = pos(p.adev_deg_per_h); lo[i] = pos(p.ci_low); hi[i] = pos(p.ci_high);
    }
    return { adev, lo, hi };
  });
  return { taus, columns };
}
