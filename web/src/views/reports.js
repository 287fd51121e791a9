// #/reports — the nightly (and on-demand) acceptance reports, newest first, with links to
// their self-contained HTML pages. "Make a report now" needs the admin token.

import { api, apiUrl, isAbort } from '../api.js';
import { h, clear, fmtTime, zoneName } from '../dom.js';
import { dbg } from '../state.js';

export function renderReports(root, _params, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const body = h('div', {}, h('p', { class: 'muted' }, 'Loading reports…'));
  const make = h('button', { type: 'button', onclick: () => makeReport() }, 'Make a report now');
  const refresh = h('button', { type: 'button', onclick: () => load() }, 'Refresh');
  clear(root).append(h('section', { class: 'card' },
    h('div', { class: 'card-head' }, h('h1', {}, 'Reports'), h('div', { class: 'actions' }, refresh, make)),
    h('p', { class: 'muted small' }, 'Each report covers the campaigns evaluated since the previous one; the HTML pages are self-contained and print on A4.'),
    body));

  async function load() {
    try {
      const r = await api('api/v1/reports', { signal });
      const reports = (r.reports || []).slice().sort((a, b) => b.id - a.id);
      dbg.reports = { count: reports.length, ids: reports.map((x) => x.id) };
      if (reports.length === 0) {
        clear(body).append(h('p', { class: 'empty' }, 'No reports yet. One is made every night at the configured report time.'));
      } else {
        const sum = (s) => {
          if (!s) return '—';
          const parts = [`${s.campaigns ?? 0} campaign${s.campaigns === 1 ? '' : 's'}`, `${s.gyros ?? 0} gyro${s.gyros === 1 ? '' : 's'}`];
          return h('span', {}, parts.join(', '), ' · ',
            h('span', { class: 'count-pass' }, `${s.pass ?? 0} pass`), ' · ',
            h('span', { class: 'count-marginal' }, `${s.marginal ?? 0} marginal`), ' · ',
            h('span', { class: 'count-fail' }, `${s.fail ?? 0} fail`),
            s.not_evaluated ? ` · ${s.not_evaluated} not evaluated` : '');
        };
        clear(body).append(h('div', { class: 'table-wrap' }, h('table', { class: 'data reports' },
          h('thead', {}, h('tr', {}, ['Report', `Made (${zoneName()})`, 'Kind', `Covers (${zoneName()})`, 'Summary', ''].map((c) => h('th', { scope: 'col' }, c)))),
          h('tbody', {}, reports.map((rep) => h('tr', { 'data-report': rep.id },
            h('td', {}, `#${rep.id}`),
            h('td', {}, fmtTime(rep.created_at)),
            h('td', {}, String(rep.kind || '—').replace(/_/g, ' '), rep.run_id ? h('span', {}, ' · ', h('a', { href: `#/runs/${rep.run_id}` }, `run #${rep.run_id}`)) : null),
            h('td', {}, `${rep.since ? fmtTime(rep.since, { seconds: false }) : 'start'} – ${fmtTime(rep.until, { seconds: false })}`),
            h('td', {}, sum(rep.summary)),
            h('td', { class: 'links' },
              h('a', { href: apiUrl(`api/v1/reports/${rep.id}.html`), target: '_blank', rel: 'noopener', class: 'report-html' }, 'HTML'),
              ' · ',
              h('a', { href: apiUrl(`api/v1/reports/${rep.id}`), target: '_blank', rel: 'noopener' }, 'JSON'))))))));
      }
      ctx.clearError();
      dbg.ready = true;
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    }
  }

  async function makeReport() {
    make.disabled = true;
    try {
      await api('api/v1/reports', { method: 'POST', body: {}, signal });
      await load();
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    } finally {
      make.disabled = false;
    }
  }

  load();
  return () => controller.abort();
}
