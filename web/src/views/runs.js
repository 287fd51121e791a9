// #/runs?q=&table=&status=&verdict=&stage=&include= — the runs list: a search box (any part of a
// serial, model or table, any case), filters, stage, progress and verdict at a glance; archived
// and deleted runs only when asked for (include=archived,deleted).
// The list refreshes every few seconds while the page is visible. Ticking 2 to 8 runs enables
// "Compare selected", which opens #/compare?runs=… (views/compare.js).

import { api, isAbort } from '../api.js';
import { h, clear, fmtTime, fmtPct, fmtNum, verdictBadge, stageBadge, progressBar, zoneName, earlyBadge } from '../dom.js';
import { dbg } from '../state.js';
import { streamBadge, earlyVerdictInfo } from './run/prepare.js';
import { compareHash, MIN_MEMBERS, MAX_MEMBERS } from '../compare_data.js';

// The at-risk badge of a run in evaluation (none while it is on track).
function earlyListBadge(ev) {
  const info = earlyVerdictInfo(ev);
  if (!info || info.level === 'ok') return null;
  const b = earlyBadge(info);
  b.title = info.summary;
  return b;
}

const REFRESH_MS = 5000;
const PAGE = 100;

// The stream badge after the status: '● live' only while data arrive, "stalled since …" when
// they stopped, nothing for a finished run (views/run/prepare.js streamBadge).
function streamCell(stream) {
  const b = streamBadge(stream, Date.now() / 1000);
  return b ? h('span', { class: `stream-badge stream-${b.state}`, 'data-stream': b.state }, ` ${b.text}`) : null;
}

export function renderRuns(root, { query }, ctx) {
  const filters = {
    q: query.get('q') || query.get('gyro') || '',
    table: query.get('table') || '',
    status: query.get('status') || '',
    verdict: query.get('verdict') || '',
    stage: query.get('stage') || '',
    include: query.get('include') || '',
  };
  const controller = new AbortController();
  let timer = null;
  let shown = PAGE;

  const gyroInput = h('input', { type: 'search', name: 'q', value: filters.q, placeholder: 'serial, model or table', spellcheck: 'false', list: 'gyro-serials' });
  const select = (name, values) => h('select', { name },
    values.map((s) => h('option', { value: s, selected: s === filters[name] }, s ? s.replace(/_/g, ' ') : 'any')));
  const verdictSelect = select('verdict', ['', 'pass', 'marginal', 'fail', 'unknown']);
  const stageSelect = select('stage', ['', 'warming_up', 'fitting', 'evaluating', 'done', 'insufficient_data', 'aborted']);
  const serials = h('datalist', { id: 'gyro-serials' });
  const tableSelect = h('select', { name: 'table' }, h('option', { value: '' }, 'any'));
  const statusSelect = h('select', { name: 'status' },
    ['', 'active', 'finished', 'aborted'].map((s) => h('option', { value: s, selected: s === filters.status }, s || 'any')));
  const includeSelect = h('select', { name: 'include' },
    [['', 'current'], ['archived', '+ archived'], ['deleted', '+ deleted'], ['archived,deleted', '+ both']]
      .map(([v, label]) => h('option', { value: v, selected: v === filters.include }, label)));
  const summary = h('span', { class: 'muted', id: 'runs-summary' });
  const body = h('div', { class: 'runs-body' }, h('p', { class: 'muted' }, 'Loading runs…'));
  const more = h('button', { type: 'button', hidden: true, onclick: () => { shown += PAGE; load(); } }, 'Show more');
  // The runs ticked for comparison, in the order they were ticked (kept across refreshes).
  const picked = [];
  const compareButton = h('button', { type: 'button', id: 'runs-compare', disabled: true, onclick: () => {
    if (picked.length >= MIN_MEMBERS && picked.length <= MAX_MEMBERS) window.location.hash = compareHash({ runs: picked });
  } }, 'Compare selected');
  const updateCompare = () => {
    const n = picked.length;
    compareButton.disabled = n < MIN_MEMBERS || n > MAX_MEMBERS;
    compareButton.textContent = n ? `Compare selected (${n})` : 'Compare selected';
    compareButton.title = n > MAX_MEMBERS ? `at most ${MAX_MEMBERS} runs` : `tick ${MIN_MEMBERS} to ${MAX_MEMBERS} runs`;
  };
  const pickBox = (id) => h('input', { type: 'checkbox', class: 'pick', 'aria-label': `compare run #${id}`, checked: picked.includes(id),
    onchange: (e) => {
      const i = picked.indexOf(id);
      if (e.target.checked && i < 0) picked.push(id);
      if (!e.target.checked && i >= 0) picked.splice(i, 1);
      updateCompare();
    } });

  const form = h('form', { class: 'filters', onsubmit: (e) => { e.preventDefault(); apply(); } },
    h('label', {}, 'Search ', gyroInput), serials,
    h('label', {}, 'Table ', tableSelect),
    h('label', {}, 'Status ', statusSelect),
    h('label', {}, 'Stage ', stageSelect),
    h('label', {}, 'Verdict ', verdictSelect),
    h('label', {}, 'Show ', includeSelect),
    h('button', { type: 'button', onclick: () => { for (const el of [gyroInput, tableSelect, statusSelect, stageSelect, verdictSelect, includeSelect]) el.value = ''; apply(); } }, 'Clear'),
    summary);
  let debounce = null;
  gyroInput.addEventListener('input', () => { clearTimeout(debounce); debounce = setTimeout(apply, 300); });
  tableSelect.addEventListener('change', apply);
  statusSelect.addEventListener('change', apply);
  stageSelect.addEventListener('change', apply);
  verdictSelect.addEventListener('change', apply);
  includeSelect.addEventListener('change', apply);

  clear(root).append(h('section', { class: 'card' },
    h('div', { class: 'card-head' }, h('h1', {}, 'Runs'), form), body, h('div', { class: 'actions' }, more, compareButton)));

  function apply() {
    filters.q = gyroInput.value.trim();
    filters.table = tableSelect.value;
    filters.status = statusSelect.value;
    filters.stage = stageSelect.value;
    filters.verdict = verdictSelect.value;
    filters.include = includeSelect.value;
    const q = new URLSearchParams(Object.entries(filters).filter(([, v]) => v));
    const hash = `#/runs${q.toString() ? `?${q}` : ''}`;
    if (window.location.hash !== hash) history.replaceState(null, '', hash);
    shown = PAGE;
    load();
  }

  api('api/v1/tables', { signal: controller.signal }).then((r) => {
    for (const t of r.tables || []) {
      tableSelect.append(h('option', { value: t.name, selected: t.name === filters.table }, t.name));
    }
    if (filters.table && tableSelect.value !== filters.table) {
      tableSelect.append(h('option', { value: filters.table, selected: true }, filters.table));
    }
  }).catch((err) => { if (!isAbort(err)) ctx.error(err); });

  let seq = 0;
  async function load() {
    clearTimeout(timer);
    const mine = ++seq;
    try {
      const r = await api('api/v1/runs', {
        params: { ...filters, limit: Math.min(shown, 1000) }, signal: controller.signal,
      });
      if (mine !== seq) return;
      ctx.clearError();
      draw(r.runs || [], r.next_cursor !== null && r.next_cursor !== undefined);
      dbg.ready = true;
    } catch (err) {
      if (isAbort(err)) return;
      ctx.error(err);
    }
    if (!controller.signal.aborted && mine === seq) timer = setTimeout(tick, REFRESH_MS);
  }
  function tick() {
    if (document.visibilityState === 'hidden') { timer = setTimeout(tick, REFRESH_MS); return; }
    load();
  }

  function draw(runs, hasMore) {
    dbg.runs = { count: runs.length, ids: runs.map((r) => r.id) };
    summary.textContent = `${runs.length} run${runs.length === 1 ? '' : 's'}${hasMore ? '+' : ''}`;
    more.hidden = !hasMore;
    clear(serials);
    for (const s of [...new Set(runs.map((r) => r.gyro && r.gyro.serial).filter(Boolean))].sort()) {
      serials.append(h('option', { value: s }));
    }
    if (runs.length === 0) {
      clear(body).append(h('p', { class: 'empty' }, 'No runs match these filters.'));
      return;
    }
    const rows = runs.map((r) => {
      const f = r.latest_fit;
      const sched = r.schedule || {};
      return h('tr', { 'data-run': r.id },
        h('td', { class: 'col-pick' }, pickBox(r.id)),
        h('td', {}, h('a', { href: `#/runs/${r.id}` }, `#${r.id}`)),
        h('td', {}, r.gyro && r.gyro.serial ? h('a', { href: `#/gyros/${encodeURIComponent(r.gyro.serial)}` }, r.gyro.serial) : '—',
          r.gyro && r.gyro.model ? h('span', { class: 'muted' }, ` ${r.gyro.model}`) : null),
        h('td', {}, r.table ? r.table.name : '—'),
        h('td', {}, h('span', { class: `status status-${r.status}` }, r.status),
          r.lifecycle && r.lifecycle.deleted_at ? h('span', { class: 'muted small' }, ' deleted')
            : r.lifecycle && r.lifecycle.archived_at ? h('span', { class: 'muted small' }, ' archived') : null,
          streamCell(r.stream)),
        h('td', {}, stageBadge(sched.stage || r.stage), ' ', earlyListBadge(sched.early_verdict)),
        h('td', { class: 'col-progress' }, progressBar(sched.progress)),
        h('td', { class: 'num' }, Number(r.samples || 0).toLocaleString('en')),
        h('td', { class: 'num' }, fmtPct(r.coverage)),
        h('td', {}, fmtTime(r.last_t)),
        h('td', { class: 'num' }, f && f.status === 'ok'
          ? `${fmtNum(f.residual_std_inner_arcsec, 3)} / ${fmtNum(f.residual_std_outer_arcsec, 3)}` : '—'),
        h('td', {}, verdictBadge(r.verdict, { status: f && f.status })));
    });
    clear(body).append(h('div', { class: 'table-wrap' }, h('table', { class: 'data runs' },
      h('thead', {}, h('tr', {}, ['', 'Run', 'Gyro', 'Table', 'Status', 'Stage', 'Progress', 'Samples',
        'Coverage', `Last sample (${zoneName()})`, 'Residual std ″ (x / y)', 'Verdict'].map((c) => h('th', { scope: 'col' }, c)))),
      h('tbody', {}, rows))));
  }

  load();
  return () => {
    controller.abort();
    clearTimeout(timer);
    clearTimeout(debounce);
  };
}
