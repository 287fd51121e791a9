// The run header: gyro, table, status, stage, progress, verdict, the schedule and the latest
// fit, with the link to the campaign report.

import { apiUrl } from '../../api.js';
import {
  h, clear, fmtTime, fmtNum, fmtPct, verdictBadge, stageBadge, progressBar, kvTable, zoneName, earlyBadge,
} from '../../dom.js';
import { nextWindowText, earlyVerdictInfo } from './prepare.js';

/** Draws the header of run r (the run JSON) into container. */
export function drawHeader(container, r) {
  const s = r.schedule || {};
  const f = r.latest_fit;
  const nw = s.next_window;
  const ev = earlyVerdictInfo(s.early_verdict);
  clear(container).append(
    h('div', { class: 'card-head' },
      h('h1', {}, `Run #${r.id} `, h('span', { class: 'muted' }, '· gyro '),
        h('a', { href: `#/gyros/${encodeURIComponent(r.gyro.serial)}` }, r.gyro.serial),
        r.gyro.model ? h('span', { class: 'muted' }, ` (${r.gyro.model})`) : null,
        h('span', { class: 'muted' }, ' · table '), r.table ? r.table.name : '—'),
      h('div', { class: 'head-badges' }, h('span', { class: `status status-${r.status}` }, r.status),
        stageBadge(s.stage || r.stage), verdictBadge(r.verdict, { status: f && f.status }))),
    h('div', { class: 'run-progress' }, progressBar(s.progress)),
    ev ? h('div', { class: `early-verdict early-${ev.level}`, id: 'early-verdict', 'data-level': ev.level },
      h('strong', {}, earlyBadge(ev), ' ', ev.summary),
      kvTable(ev.axes)) : null,
    h('div', { class: 'grid-3 kv-grid' },
      kvTable([
        ['First sample', `${fmtTime(r.first_t)} ${zoneName()}`],
        ['Last sample', `${fmtTime(r.last_t)} ${zoneName()}`],
        ['Samples', Number(r.samples || 0).toLocaleString('en')],
        ['Coverage', fmtPct(r.coverage)],
      ]),
      kvTable([
        ['Plan', r.plan ? `warm-up ${r.plan.warmup_h === 'auto' ? `auto (≤ ${r.plan.warmup_max_h} h)` : `${r.plan.warmup_h} h`} · fit ${r.plan.fit_h} h · eval ${r.plan.eval_h} h${r.plan.rolling ? ' · rolling' : ''}` : '—'],
        ['Min coverage', r.plan ? fmtPct(r.plan.min_coverage) : '—'],
        ['Next window', nw ? nextWindowText(nw) : '—'],
        ['Latitude', r.table && Number.isFinite(r.table.latitude_deg) ? `${r.table.latitude_deg}°` : '—'],
      ]),
      kvTable([
        ['Latest fit', f ? `#${f.id} · ${f.method} · ${f.trigger}${f.stale ? ' · stale' : ''}` : 'none yet'],
        ['Residual std', f && f.status === 'ok' ? `${fmtNum(f.residual_std_inner_arcsec, 4)}″ / ${fmtNum(f.residual_std_outer_arcsec, 4)}″` : '—'],
        ['ωd / ωe', f && Number.isFinite(f.omega_d_over_sidereal) ? fmtNum(f.omega_d_over_sidereal, 8) : '—'],
        ['Report', f && f.status === 'ok'
          ? h('a', { href: apiUrl(`api/v1/runs/${r.id}/report.html`), target: '_blank', rel: 'noopener', id: 'run-report-link' }, 'campaign report (HTML)')
          : h('span', { class: 'muted' }, 'once the campaign is evaluated')],
      ])),
  );
}
