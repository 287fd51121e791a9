// #/compare?runs=ID,ID…&gyros=SERIAL,… — two to eight runs (or gyros: each its newest run with a
// fit) overlaid from GET api/v1/compare: θx and θy over hours since each run's start, the
// day-3 residuals, the Allan deviation of each axis (log–log, 95 % bands), one colour per
// member with a legend, and the decisive fits' coefficients with each member's delta against
// the first (the reference), its combined SE and z (core/METHOD.md §11). The pure parts are
// in web/src/compare_data.js.

import { api, isAbort, ApiError } from '../api.js';
import { h, clear, fmtNum, fmtSe, verdictBadge, fmtTime, zoneName } from '../dom.js';
import { Plot, joinSeries, allanPlot, numTicks } from '../plots.js';
import { dbg } from '../state.js';
import {
  parseSelection, compareHash, memberLabel, memberColor, angleTables, residualTables, allanCurves, deltaRows, zStands,
  MIN_MEMBERS, MAX_MEMBERS,
} from '../compare_data.js';

const MAX_POINTS = 2000; // per series and member

/** uPlot options of an overlay over hours since each run's start. */
function hoursOptions(yLabel, members, decimals) {
  return {
    height: 260,
    scales: { x: { time: false } },
    axes: [
      { label: 'hours since the run started', stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: numTicks },
      { label: yLabel, size: 70, stroke: '#555', grid: { stroke: '#eceff3' }, ticks: { stroke: '#d0d5dc' }, values: numTicks },
    ],
    series: [
      { label: 'h', value: (u, v) => (v === null || v === undefined ? '—' : v.toFixed(3)) },
      ...members.map((m, i) => ({
        label: memberLabel(m), stroke: memberColor(i), width: 1.25, spanGaps: true, points: { show: false },
        value: (u, v) => (v === null || v === undefined ? '—' : v.toFixed(decimals)),
      })),
    ],
    legend: { live: true },
  };
}

export function renderCompare(root, { query }, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const plots = [];
  const sel = parseSelection(query);
  const runsInput = h('input', { type: 'search', name: 'runs', value: sel.runs.join(','), placeholder: 'run ids: 12,13', spellcheck: 'false' });
  const gyrosInput = h('input', { type: 'search', name: 'gyros', value: sel.gyros.join(','), placeholder: 'serials (newest fitted run)', spellcheck: 'false' });
  const form = h('form', { class: 'filters', onsubmit: (e) => {
    e.preventDefault();
    const next = parseSelection(new URLSearchParams({ runs: runsInput.value, gyros: gyrosInput.value }));
    window.location.hash = compareHash(next);
  } },
  h('label', {}, 'Runs ', runsInput), h('label', {}, 'Gyros ', gyrosInput), h('button', { type: 'submit' }, 'Compare'));
  const members = h('div', { id: 'compare-members' }, h('p', { class: 'muted' }, 'Loading…'));
  const box = (id) => h('div', { id, class: 'plot-box' });
  const el = {
    x: box('plot-compare-x'), y: box('plot-compare-y'), rx: box('plot-compare-resid-inner'), ry: box('plot-compare-resid-outer'),
    ax: box('plot-compare-allan-inner'), ay: box('plot-compare-allan-outer'),
  };
  const table = h('div', { id: 'compare-table-box' });
  clear(root).append(
    h('section', { class: 'card' }, h('div', { class: 'card-head' }, h('h1', {}, 'Compare runs'), form), members),
    h('div', { class: 'grid-2' },
      h('section', { class: 'card' }, h('h2', {}, 'θx (inner axis, °)'), el.x),
      h('section', { class: 'card' }, h('h2', {}, 'θy (outer axis, °)'), el.y)),
    h('div', { class: 'grid-2' },
      h('section', { class: 'card' }, h('h2', {}, 'Day-3 residuals, inner (θx, ″)'), el.rx),
      h('section', { class: 'card' }, h('h2', {}, 'Day-3 residuals, outer (θy, ″)'), el.ry)),
    h('div', { class: 'grid-2' },
      h('section', { class: 'card' }, h('h2', {}, 'Allan deviation, inner (°/h, 95 % bands)'), el.ax),
      h('section', { class: 'card' }, h('h2', {}, 'Allan deviation, outer (°/h, 95 % bands)'), el.ay)),
    h('section', { class: 'card' }, h('h2', {}, 'Coefficients and deltas against the reference'), table));

  const total = sel.runs.length + sel.gyros.length;
  if (total < MIN_MEMBERS || total > MAX_MEMBERS) {
    clear(members).append(h('p', { class: 'empty' },
      `Pick ${MIN_MEMBERS} to ${MAX_MEMBERS} runs (run ids) or gyros (serials) to compare — or tick them on `,
      h('a', { href: '#/runs' }, 'the runs list'), '.'));
    dbg.compare = { members: 0 };
    dbg.ready = true;
    return () => controller.abort();
  }

  (async () => {
    try {
      const c = await api('api/v1/compare', {
        params: { runs: sel.runs.join(','), gyros: sel.gyros.join(','), max_points: MAX_POINTS }, signal,
      });
      const ms = c.members || [];
      drawMembers(members, ms);
      const put = (container, name, opts, data) => plots.push(new Plot(container, name, opts, data));
      put(el.x, 'compare_theta_x', hoursOptions('θx (°)', ms, 5), joinSeries(angleTables(ms, 'theta_x')));
      put(el.y, 'compare_theta_y', hoursOptions('θy (°)', ms, 5), joinSeries(angleTables(ms, 'theta_y')));
      put(el.rx, 'compare_resid_inner', hoursOptions('residual (″)', ms, 2), joinSeries(residualTables(ms, 'inner_arcsec')));
      put(el.ry, 'compare_resid_outer', hoursOptions('residual (″)', ms, 2), joinSeries(residualTables(ms, 'outer_arcsec')));
      for (const [container, axis] of [[el.ax, 'inner'], [el.ay, 'outer']]) {
        const curves = allanCurves(ms, axis);
        if (!curves.length) {
          clear(container).append(h('p', { class: 'empty' }, 'No member has an Allan curve for this axis yet.'));
          continue;
        }
        const a = allanPlot(curves);
        put(container, `compare_allan_${axis}`, a.opts, a.data);
      }
      drawTable(table, c, ms);
      dbg.compare = { members: ms.length, runs: ms.map((m) => m.run_id), reference: c.reference_run_id, rows: (c.table || []).length };
      dbg.ready = true;
    } catch (err) {
      if (isAbort(err)) return;
      if (err instanceof ApiError && (err.status === 400 || err.status === 404)) {
        clear(members).append(h('p', { class: 'empty', id: 'compare-error' }, err.message));
        dbg.compare = { members: 0, error: err.message };
        dbg.ready = true;
        return;
      }
      ctx.error(err);
    }
  })();

  return () => {
    controller.abort();
    for (const p of plots) p.destroy();
    dbg.compare = null;
  };
}

// The members: colour, run, gyro, table, status, verdict, the decisive fit and the data span.
function drawMembers(el, ms) {
  const rows = ms.map((m, i) => h('tr', { 'data-member': m.run_id },
    h('td', {}, h('span', { class: 'swatch', style: { background: memberColor(i) } }), i === 0 ? ' reference' : ''),
    h('td', {}, h('a', { href: `#/runs/${m.run_id}` }, `#${m.run_id}`)),
    h('td', {}, h('a', { href: `#/gyros/${encodeURIComponent(m.gyro.serial)}` }, m.gyro.serial),
      m.gyro.model ? h('span', { class: 'muted' }, ` ${m.gyro.model}`) : null),
    h('td', {}, m.table),
    h('td', {}, h('span', { class: `status status-${m.status}` }, m.status)),
    h('td', {}, fmtTime(m.t0, { seconds: false })),
    h('td', {}, m.fit ? `#${m.fit.id} ${m.fit.source}` : h('span', { class: 'muted' }, m.fit_reason || '—')),
    h('td', {}, verdictBadge(m.verdict))));
  clear(el).append(
    h('p', { class: 'muted small' }, 'Times are hours since each run\'s first sample, so campaigns of different dates overlay; deltas are each member minus the reference (the first), with SE = √(SE_ref² + SE²) and z = Δ / SE.'),
    h('div', { class: 'table-wrap' }, h('table', { class: 'data', id: 'compare-members-table' },
      h('thead', {}, h('tr', {}, ['', 'Run', 'Gyro', 'Table', 'Status', `Start (${zoneName()})`, 'Decisive fit', 'Verdict'].map((c) => h('th', { scope: 'col' }, c)))),
      h('tbody', {}, rows))));
}

// One row per coefficient: the reference's value ± SE, then per member its value ± SE, its
// delta ± combined SE and z (bold past |z| > 2).
function drawTable(el, c, ms) {
  const rows = deltaRows(c.table);
  const head = ['Coefficient', 'Unit', `${memberLabel(ms[0])} (reference)`];
  for (const m of ms.slice(1)) head.push(memberLabel(m), `Δ ${memberLabel(m)}`, 'z');
  const body = rows.map((r) => {
    const cells = [h('th', { scope: 'row' }, r.label), h('td', {}, r.unit)];
    r.cells.forEach((cell, k) => {
      cells.push(h('td', { class: 'num' }, fmtSe(cell.value, cell.se)));
      if (k === 0) return;
      cells.push(h('td', { class: 'num', 'data-delta': cell.delta === null ? 'none' : 'value' }, fmtSe(cell.delta, cell.delta_se)));
      cells.push(h('td', { class: `num${zStands(cell.z) ? ' z-high' : ''}`, title: Number.isFinite(cell.p) ? `p = ${fmtNum(cell.p, 2)} (two-sided)` : null }, fmtNum(cell.z, 3)));
    });
    return h('tr', { 'data-key': r.key }, cells);
  });
  clear(el).append(h('div', { class: 'table-wrap' }, h('table', { class: 'data compare-table', id: 'compare-table', 'data-members': String(ms.length) },
    h('thead', {}, h('tr', {}, head.map((t) => h('th', { scope: 'col' }, t)))),
    h('tbody', {}, body))),
  h('p', { class: 'muted small' }, 'z: the delta in units of its combined in-run SE; the run-to-run (turn-on) spread of a gyro is not in it — see the gyro page for that (core/METHOD.md §8, §11).'));
}
