// #/gyros/SERIAL — every campaign of one gyro over time: residual std and drift coefficients
// per evaluated window (plots), a table of the campaigns with their verdicts, and the
// history statistics per coefficient (GET …/history: run-to-run repeatability and aging,
// core/METHOD.md §8).

import { api, isAbort, ApiError } from '../api.js';
import { h, clear, fmtTime, fmtNum, fmtSe, fmtPct, verdictBadge, stageBadge, zoneName } from '../dom.js';
import { Plot, COLORS, timeOptions, paddedTimeRange } from '../plots.js';
import { dbg } from '../state.js';
import { compareHash, MIN_MEMBERS, MAX_MEMBERS } from '../compare_data.js';

const DETAIL_MAX = 40; // fits whose full drift coefficients (with SE) are fetched

export function renderGyro(root, { serial }, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const plots = [];
  const head = h('div', { class: 'card-head' }, h('h1', {}, 'Gyro ', serial));
  const body = h('div', {}, h('p', { class: 'muted' }, 'Loading…'));
  const stdPlot = h('div', { id: 'plot-gyro-std' });
  const biasPlot = h('div', { id: 'plot-gyro-bias' });
  const coefPlot = h('div', { id: 'plot-gyro-coef' });
  clear(root).append(
    h('section', { class: 'card' }, head, body),
    h('div', { class: 'grid-3' },
      h('section', { class: 'card' }, h('h2', {}, 'Residual std (″)'), stdPlot),
      h('section', { class: 'card' }, h('h2', {}, 'Constant drift a0, b0 (°/h)'), biasPlot),
      h('section', { class: 'card' }, h('h2', {}, 'a1, a2, b1, b2 (1/h)'), coefPlot)),
    h('section', { class: 'card' }, h('h2', {}, 'Campaigns'), h('div', { id: 'gyro-campaigns' })),
    h('section', { class: 'card' }, h('h2', {}, 'Repeatability and aging (finished campaigns)'),
      h('div', { id: 'gyro-history' }, h('p', { class: 'muted' }, 'Loading…'))));
  const campaigns = root.querySelector('#gyro-campaigns');
  renderHistory(root.querySelector('#gyro-history'), serial, signal, plots);

  (async () => {
    try {
      const g = await api(`api/v1/gyros/${encodeURIComponent(serial)}`, { signal });
      const runs = (g.runs || []).slice().sort((a, b) => (a.first_t ?? 0) - (b.first_t ?? 0));
      // one point per evaluated window: the current fits with a result
      const points = [];
      for (const r of runs) {
        for (const f of r.fits || []) {
          if (f.status !== 'ok' || f.current === false) continue;
          const t = f.eval && Number.isFinite(f.eval.from) ? f.eval.from : r.first_t;
          points.push({ run: r, fit: f, t });
        }
      }
      points.sort((a, b) => a.t - b.t || a.fit.id - b.fit.id);
      const details = new Map();
      await Promise.all(points.slice(-DETAIL_MAX).map(async (p) => {
        try {
          details.set(p.fit.id, await api(`api/v1/fits/${p.fit.id}`, { signal }));
        } catch (err) {
          if (isAbort(err)) throw err;
        }
      }));
      dbg.gyro = { serial, runs: runs.length, points: points.length };
      // "compare runs": the runs with a current ok fit, oldest first (the reference), at most
      // the newest MAX_MEMBERS of them.
      const fitted = runs.filter((r) => (r.fits || []).some((f) => f.status === 'ok' && f.current !== false && !f.stale)).map((r) => r.id);
      const compareIds = fitted.slice(-MAX_MEMBERS);
      const compareLink = compareIds.length >= MIN_MEMBERS
        ? h('span', {}, ' · ', h('a', { href: compareHash({ runs: compareIds }), id: 'gyro-compare-link' }, `compare runs (${compareIds.length})`))
        : null;
      clear(body).append(
        h('p', {}, g.model ? h('span', {}, 'Model ', h('a', { href: `#/models/${encodeURIComponent(g.model)}`, id: 'gyro-model-link' }, g.model), ' (fleet control charts) · ') : '', `${runs.length} run${runs.length === 1 ? '' : 's'}, ${points.length} evaluated window${points.length === 1 ? '' : 's'}. `,
          h('a', { href: `#/runs?gyro=${encodeURIComponent(serial)}` }, 'Runs of this gyro'), compareLink));

      const t = points.map((p) => p.t);
      const dd = (p, k) => {
        const d = details.get(p.fit.id);
        if (d && d.drift && Number.isFinite(d.drift[k])) return d.drift[k];
        return Number.isFinite(p.fit[k]) ? p.fit[k] : null;
      };
      const opts = (yLabel, series) => {
        const o = timeOptions({ yLabel, height: 220, series, syncKey: `gyro-${serial}`, xRange: paddedTimeRange, cursor: { drag: { x: false, y: false } } });
        for (const s of o.series.slice(1)) s.points = { show: true, size: 8, fill: s.stroke };
        return o;
      };
      plots.push(new Plot(stdPlot, 'gyro_std', opts('std (″)', [
        { label: 'inner ″', color: COLORS.inner, decimals: 3 }, { label: 'outer ″', color: COLORS.outer, decimals: 3 }]),
      [t, points.map((p) => p.fit.residual_std_inner_arcsec ?? null), points.map((p) => p.fit.residual_std_outer_arcsec ?? null)]));
      plots.push(new Plot(biasPlot, 'gyro_bias', opts('°/h', [
        { label: 'a0 °/h', color: COLORS.inner, decimals: 6 }, { label: 'b0 °/h', color: COLORS.outer, decimals: 6 }]),
      [t, points.map((p) => dd(p, 'a0_deg_per_h')), points.map((p) => dd(p, 'b0_deg_per_h'))]));
      plots.push(new Plot(coefPlot, 'gyro_coef', opts('1/h', [
        { label: 'a1', color: '#1f6fb4', decimals: 8 }, { label: 'a2', color: '#74c0fc', decimals: 8 },
        { label: 'b1', color: '#d9480f', decimals: 8 }, { label: 'b2', color: '#ffa94d', decimals: 8 }]),
      [t, ...['a1_per_h', 'a2_per_h', 'b1_per_h', 'b2_per_h'].map((k) => points.map((p) => dd(p, k)))]));

      const rows = [];
      for (const r of runs.slice().reverse()) {
        const fits = (r.fits || []).filter((f) => f.current !== false);
        const rowsFor = fits.length ? fits : [null];
        for (const f of rowsFor) {
          const d = f ? details.get(f.id) : null;
          const drift = d && d.drift;
          rows.push([
            h('a', { href: `#/runs/${r.id}` }, `#${r.id}`),
            r.table ? r.table.name : '—',
            `${fmtTime(r.first_t, { seconds: false })} – ${fmtTime(r.last_t, { seconds: false })}`,
            stageBadge(r.schedule ? r.schedule.stage : r.stage),
            fmtPct(r.coverage),
            f ? `#${f.id} ${f.window_key || ''}` : '—',
            f && f.eval ? fmtTime(f.eval.from, { seconds: false }) : '—',
            f && f.status === 'ok' ? `${fmtNum(f.residual_std_inner_arcsec, 4)} / ${fmtNum(f.residual_std_outer_arcsec, 4)}` : (f ? f.status.replace(/_/g, ' ') : '—'),
            drift ? fmtSe(drift.a0_deg_per_h, drift.a0_deg_per_h_se) : (f ? fmtNum(f.a0_deg_per_h, 4) : '—'),
            drift ? fmtSe(drift.b0_deg_per_h, drift.b0_deg_per_h_se) : (f ? fmtNum(f.b0_deg_per_h, 4) : '—'),
            f && Number.isFinite(f.omega_d_over_sidereal) ? fmtNum(f.omega_d_over_sidereal, 7) : '—',
            verdictBadge(f ? f.verdict : r.verdict, { status: f && f.status }),
          ]);
        }
      }
      clear(campaigns).append(rows.length ? h('div', { class: 'table-wrap' }, h('table', { class: 'data' },
        h('thead', {}, h('tr', {}, ['Run', 'Table', `Data (${zoneName()})`, 'Stage', 'Coverage', 'Fit', 'Eval from', 'Residual std ″ (x / y)', 'a0 (°/h)', 'b0 (°/h)', 'ωd / ωe', 'Verdict'].map((c) => h('th', { scope: 'col' }, c)))),
        h('tbody', {}, rows.map((cells) => h('tr', {}, cells.map((c) => h('td', {}, c))))))) : h('p', { class: 'empty' }, 'No campaigns.'));
      dbg.ready = true;
    } catch (err) {
      if (isAbort(err)) return;
      if (err instanceof ApiError && err.status === 404) {
        clear(body).append(h('p', {}, `No gyro ${serial}. `, h('a', { href: '#/runs' }, 'Back to the runs.')));
        return;
      }
      ctx.error(err);
    }
  })();

  return () => {
    controller.abort();
    for (const p of plots) p.destroy();
    dbg.gyro = null;
  };
}

// A block of the history answer is an object, or {"error": {code, message}}.
const failed = (b) => !b || b.error;

// One row per coefficient: points, random-effects mean, run-to-run τ with its interval,
// the homogeneity test and its reading, the aging slope per 30 days and the alarms.
async function renderHistory(el, serial, signal, plots) {
  let hist;
  try {
    hist = await api(`api/v1/gyros/${encodeURIComponent(serial)}/history`, { signal });
  } catch (err) {
    if (isAbort(err)) return;
    clear(el).append(h('p', { class: 'muted' }, err instanceof ApiError && err.status === 404 ? 'No history.' : `History unavailable: ${err.message}`));
    return;
  }
  const allAlarms = hist.alarms || [];
  const rows = Object.entries(hist.coefficients || {}).map(([key, c]) => {
    const r = c.repeatability;
    const a = c.aging;
    const alarms = allAlarms.filter((al) => al.coefficient === key).map(alarmText);
    if (!alarms.length && !failed(a) && a.limits) alarms.push(limitsText(a.limits));
    return [
      key, c.unit, String((c.points || []).length),
      failed(r) ? '—' : fmtSe(r.mean, r.mean_se),
      failed(r) ? '—' : `${fmtNum(r.tau, 3)} (${fmtNum(r.tau_ci_low, 2)} – ${fmtNum(r.tau_ci_high, 2)})`,
      failed(r) ? (r && r.error ? r.error.code.replace(/_/g, ' ') : '—') : `${r.test === 'anova_f' ? 'F' : 'Q'} p = ${fmtNum(r.p, 2)}: ${r.reading}`,
      failed(a) ? (a && a.error ? a.error.code.replace(/_/g, ' ') : '—') : `${fmtSe(a.slope_per_30d, a.slope_per_30d_se)} (p = ${fmtNum(a.p, 2)})`,
      alarms.length ? alarms.join('; ') : '—',
    ];
  });
  const banner = allAlarms.length
    ? h('p', { class: 'warnings-box', id: 'gyro-aging-alarms', role: 'alert' },
      h('strong', {}, `Aging alarm${allAlarms.length === 1 ? '' : 's'}: `),
      allAlarms.map((al) => `${al.coefficient} ${alarmText(al)}`).join('; '), '.')
    : null;
  clear(el).append(
    h('p', {}, `${hist.campaigns} finished campaign${hist.campaigns === 1 ? '' : 's'}; tests at α = ${hist.alpha}; slopes per ${hist.aging_period_days} days. `,
      hist.profile ? `Aging limits: the acceptance profile of model ${hist.profile} (limits.aging), unless given in the query.` : 'No acceptance profile for this gyro\'s model: no aging limits.'),
    banner || '',
    h('div', { class: 'table-wrap' }, h('table', { class: 'data', id: 'gyro-history-table' },
      h('thead', {}, h('tr', {}, ['Coefficient', 'Unit', 'Points', 'Mean', 'Run-to-run τ (95 %)', 'Test', 'Slope / 30 d', 'Alarms'].map((c) => h('th', { scope: 'col' }, c)))),
      h('tbody', {}, rows.map((cells) => h('tr', {}, cells.map((c) => h('td', {}, c))))))));
  renderHistoryChart(el, hist, plots);
}

// An alarm of the history answer: the slope or the jump between two campaigns over its limit,
// and where the limit came from (the model's profile or the query).
function alarmText(al) {
  if (al.kind === 'slope') return `slope ${fmtNum(al.value, 3)} / 30 d over ±${fmtNum(al.limit, 3)} (${al.limit_source})`;
  return `jump ${fmtNum(al.value, 3)} run #${al.from_run} → #${al.to_run} over ±${fmtNum(al.limit, 3)} (${al.limit_source})`;
}

// The limits a coefficient was judged against, when there is no alarm: "none", or "within …".
function limitsText(l) {
  const parts = [];
  if (l.slope_per_30d !== null && l.slope_per_30d !== undefined) parts.push(`slope ±${fmtNum(l.slope_per_30d, 3)} (${l.slope_source})`);
  if (l.jump !== null && l.jump !== undefined) parts.push(`jump ±${fmtNum(l.jump, 3)} (${l.jump_source})`);
  return parts.length ? `within ${parts.join(', ')}` : '—';
}

// One coefficient over the gyro's life: each campaign's estimate with ±2 SE error bars (its
// in-run uncertainty) and the random-effects mean; a select picks the coefficient.
function renderHistoryChart(el, hist, plots) {
  const entries = Object.entries(hist.coefficients || {}).filter(([, c]) => (c.points || []).length);
  if (!entries.length) return;
  const select = h('select', { name: 'coefficient', 'aria-label': 'Coefficient' },
    entries.map(([key, c]) => h('option', { value: key }, `${key} (${c.unit})`)));
  const box = h('div', { class: 'plot-box', id: 'gyro-history-chart' });
  el.append(h('p', {}, h('label', {}, 'Coefficient over time (±2 SE) ', select)), box);
  let plot = null;
  const draw = () => {
    const c = hist.coefficients[select.value];
    const pts = (c.points || []).filter((p) => Number.isFinite(p.t) && Number.isFinite(p.value));
    const t = pts.map((p) => p.t);
    const v = pts.map((p) => p.value);
    const se = pts.map((p) => (Number.isFinite(p.se) ? p.se : 0));
    const r = c.repeatability;
    const mean = !failed(r) && Number.isFinite(r.mean) ? pts.map(() => r.mean) : pts.map(() => null);
    const lo = Math.min(...v.map((x, i) => x - 2 * se[i]));
    const hi = Math.max(...v.map((x, i) => x + 2 * se[i]));
    const pad = (hi - lo) * 0.08 || Math.abs(hi) * 0.1 || 1;
    const o = timeOptions({ yLabel: c.unit, height: 220, xRange: paddedTimeRange,
      series: [{ label: select.value, color: COLORS.inner, decimals: 8 }, { label: 'mean', color: '#868e96', dash: [6, 4], decimals: 8 }],
      cursor: { drag: { x: false, y: false } },
      hooks: { draw: [(u) => {
        // The error bars: a vertical stroke from value − 2 SE to value + 2 SE at each point.
        const ctx = u.ctx;
        ctx.save();
        ctx.strokeStyle = COLORS.inner;
        ctx.lineWidth = 1.5 * devicePixelRatio;
        for (let i = 0; i < t.length; i++) {
          const x = u.valToPos(t[i], 'x', true);
          ctx.beginPath();
          ctx.moveTo(x, u.valToPos(v[i] - 2 * se[i], 'y', true));
          ctx.lineTo(x, u.valToPos(v[i] + 2 * se[i], 'y', true));
          ctx.stroke();
        }
        ctx.restore();
      }] } });
    o.scales.y = { range: () => [lo - pad, hi + pad] };
    o.series[1].points = { show: true, size: 8, fill: COLORS.inner };
    o.series[1].width = 0;
    box.dataset.errorBars = String(t.length);
    if (plot) { plot.destroy(); plots.splice(plots.indexOf(plot), 1); }
    plot = new Plot(box, 'gyro_history', o, [t, v, mean]);
    plots.push(plot);
  };
  select.addEventListener('change', draw);
  draw();
}
