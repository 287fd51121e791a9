// #/models/MODEL — the fleet control charts of one gyro model (GET …/models/{model}/spc,
// core/METHOD.md §9): per metric an individuals chart (campaign values in campaign order,
// centre, ±3σ̂ limits, the acceptance limit, points that fire a Nelson rule in red) and a
// moving-range chart, the rule violations naming serials and runs, and the capability.

import { api, isAbort, ApiError } from '../api.js';
import { h, clear, fmtNum } from '../dom.js';
import { Plot, numTicks } from '../plots.js';
import { dbg } from '../state.js';

const RED = '#c92a2a';

const series = (label, stroke, extra = {}) => ({
  label, stroke, width: 1.25, points: { show: false },
  value: (u, v) => (v === null || v === undefined ? '—' : fmtNum(v, 5)), ...extra,
});

function chartOptions(yLabel, extraSeries) {
  return {
    height: 220,
    scales: { x: { time: false } },
    axes: [
      { label: 'campaign (model order)', stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: numTicks },
      { label: yLabel, size: 70, stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: numTicks },
    ],
    series: [{ label: 'campaign' }, ...extraSeries],
    legend: { live: true },
  };
}

const flat = (n, v) => Array.from({ length: n }, () => (Number.isFinite(v) ? v : null));

export function renderModel(root, { model }, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const plots = [];
  const body = h('div', {}, h('p', { class: 'muted' }, 'Loading…'));
  const charts = h('div', { id: 'model-charts' });
  clear(root).append(
    h('section', { class: 'card' }, h('div', { class: 'card-head' }, h('h1', {}, 'Gyro model ', model)), body),
    charts);

  (async () => {
    try {
      const spc = await api(`api/v1/models/${encodeURIComponent(model)}/spc`, { signal });
      const violations = [];
      for (const [key, m] of Object.entries(spc.metrics || {})) {
        for (const v of m.violations || []) violations.push({ key, ...v });
      }
      dbg.model = { model, campaigns: spc.campaigns, violations: violations.length, outOfControl: spc.out_of_control };
      clear(body).append(
        h('p', {}, `${spc.campaigns} campaign${spc.campaigns === 1 ? '' : 's'} of ${spc.gyros} gyro${spc.gyros === 1 ? '' : 's'}; `,
          spc.out_of_control ? h('strong', { class: 'warn' }, 'out of control') : 'in control',
          ` (Nelson rules ${(spc.analysis.rules || []).join(', ')}). Inputs SHA-256 `, h('code', {}, spc.analysis.inputs_sha256.slice(0, 16)), '…'),
        violations.length ? h('div', { class: 'table-wrap' }, h('table', { class: 'data', id: 'model-violations' },
          h('thead', {}, h('tr', {}, ['Metric', 'Rule', 'Pattern', 'Serials', 'Points'].map((c) => h('th', { scope: 'col' }, c)))),
          h('tbody', {}, violations.map((v) => {
            const pts = spc.metrics[v.key].points;
            return h('tr', {}, [
              v.key, `Nelson ${v.rule}`, v.name,
              h('span', {}, ...v.serials.flatMap((s, i) => [i ? ', ' : '', h('a', { href: `#/gyros/${encodeURIComponent(s)}` }, s)])),
              h('span', {}, ...v.indices.flatMap((i, k) => [k ? ', ' : '', h('a', { href: `#/runs/${pts[i].run}` }, `${i + 1}`)])),
            ].map((c) => h('td', {}, c)));
          })))) : h('p', { class: 'muted' }, 'No rule fired.'));

      for (const [key, m] of Object.entries(spc.metrics || {})) {
        const card = h('section', { class: 'card' }, h('h2', {}, `${m.label} (${m.unit})`));
        charts.append(card);
        if (!m.chart) {
          card.append(h('p', { class: 'muted' }, m.error ? m.error.message : 'No chart.'));
          continue;
        }
        const n = m.points.length;
        const x = m.points.map((_, i) => i + 1);
        const y = m.points.map((p) => p.value);
        const fired = new Set(m.violations.flatMap((v) => v.indices));
        const red = y.map((v, i) => (fired.has(i) ? v : null));
        const lim = m.limit ? m.limit.value : null;
        const iEl = h('div', { id: `plot-model-${key}` });
        const mrEl = h('div', { id: `plot-model-${key}-mr` });
        const cap = m.capability;
        card.append(iEl, mrEl, h('p', {},
          `centre ${fmtNum(m.chart.centre, 5)}, σ̂ within ${fmtNum(m.chart.sigma_within, 3)}, limits ${fmtNum(m.chart.lcl, 5)} – ${fmtNum(m.chart.ucl, 5)}. `,
          cap ? `Cpk ${fmtNum(cap.cpk, 3)} (95 % ${fmtNum(cap.cpk_ci_low, 3)} – ${fmtNum(cap.cpk_ci_high, 3)}), Ppk ${fmtNum(cap.ppk, 3)} against ${m.limit.two_sided ? '±' : '≤ '}${fmtNum(lim, 4)} (${m.limit.source}).`
            : `No capability: ${m.capability_reason}.`));
        const dashed = { dash: [5, 4] };
        const extra = [
          series(`${key}`, '#1f6fb4', { points: { show: true, size: 6, fill: '#1f6fb4' } }),
          series('fired', RED, { width: 0, points: { show: true, size: 9, fill: RED } }),
          series('centre', '#555'),
          series('UCL', RED, dashed),
          series('LCL', RED, dashed),
        ];
        const data = [x, y, red, flat(n, m.chart.centre), flat(n, m.chart.ucl), flat(n, m.chart.lcl)];
        if (Number.isFinite(lim)) {
          extra.push(series('limit', '#2f9e44', dashed));
          data.push(flat(n, lim));
          if (m.limit.two_sided) {
            extra.push(series('−limit', '#2f9e44', dashed));
            data.push(flat(n, -lim));
          }
        }
        plots.push(new Plot(iEl, `model_${key}`, chartOptions(`${key} (${m.unit})`, extra), data));
        const mrAbove = new Set(m.mr.above);
        plots.push(new Plot(mrEl, `model_${key}_mr`, chartOptions(`MR (${m.unit})`, [
          series('MR', '#1f6fb4', { points: { show: true, size: 5, fill: '#1f6fb4' } }),
          series('above UCL', RED, { width: 0, points: { show: true, size: 9, fill: RED } }),
          series('MR̄', '#555'),
          series('UCL', RED, dashed),
        ]), [x, m.mr.values, m.mr.values.map((v, i) => (mrAbove.has(i) ? v : null)), flat(n, m.mr.centre), flat(n, m.mr.ucl)]));
      }
      dbg.ready = true;
    } catch (err) {
      if (isAbort(err)) return;
      if (err instanceof ApiError && err.status === 404) {
        clear(body).append(h('p', {}, `No gyro of model ${model}. `, h('a', { href: '#/runs' }, 'Back to the runs.')));
        dbg.ready = true;
        return;
      }
      ctx.error(err);
    }
  })();

  return () => {
    controller.abort();
    for (const p of plots) p.destroy();
    dbg.model = null;
  };
}
