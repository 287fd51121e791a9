// The fit card: the fit selector (the run's fits, newest first), the shown fit's status line,
// its warnings, plots and tables. Follows the run's latest fit until the user picks one.

import { h, clear, fmtTime, fmtPct, verdictBadge, kvTable, zoneName } from '../../dom.js';
import { isAbort } from '../../api.js';
import { dbg } from '../../state.js';
import { createFitPlots } from './fit_plots.js';
import { drawFitTables } from './fit_tables.js';
import { drawWarnings } from './warnings_view.js';
import { sortedFits, targetFit, fitOptionLabel } from './prepare.js';

/** A fit without a result: its status, the reason and its windows. */
function fitProblem(fit) {
  const rows = [['Status', String(fit.status || 'unknown').replace(/_/g, ' ')]];
  const msg = (fit.error && (fit.error.message || fit.error)) || fit.message;
  if (msg) rows.push(['Reason', String(msg)]);
  for (const key of ['fit', 'eval']) {
    const w = fit.windows && fit.windows[key];
    if (w) rows.push([`${key === 'fit' ? 'Fit' : 'Evaluation'} window`, `${fmtTime(w.from)} – ${fmtTime(w.to)} · coverage ${fmtPct(w.coverage)}${Number.isFinite(w.gap_count) ? ` · ${w.gap_count} gaps` : ''}`]);
  }
  return h('div', {}, h('p', {}, verdictBadge(null, { status: fit.status }), ` fit #${fit.id} has no result.`), kvTable(rows));
}

/** The one-line summary of a fit with a result. */
function fitSummary(fit) {
  return h('p', { class: 'fit-summary' }, verdictBadge(fit.verdict && fit.verdict.result), ' ',
    `fit #${fit.id} · ${fit.method} (${fit.model && fit.model.coordinates ? `${fit.model.coordinates} coordinates` : ''}) · ${fit.trigger} · window ${fit.window_key || '—'} · computed ${fmtTime(fit.created_at)} ${zoneName()}${fit.stale ? ' · stale: new samples arrived in its window' : ''} · limits: ${fit.limits_source || '—'}`);
}

/** The fit card in el. data: runData(); getRun() → the last run JSON (or null);
 *  setNominal(series | null): the shown fit's nominal curve for the phase portrait;
 *  onError(err): a failed request (not an abort); getNotes() → the run's notes marked on the
 *  time plots. An answer that arrives after a newer request is dropped. */
export function createFitView({ el, data, getRun, setNominal, onError, getNotes = () => null }) {
  const plots = createFitPlots(el, getNotes);
  let chosen = null; // a fit the user picked; null: follow the run's latest
  let shown = null;
  let fitsSeq = 0;
  let fitSeq = 0;

  function showStatus(node) {
    clear(el.fitStatus);
    if (node) el.fitStatus.append(node);
  }

  async function loadFits() {
    const mine = ++fitsSeq;
    try {
      const answer = await data.fits();
      if (mine !== fitsSeq) return;
      const fits = sortedFits(answer);
      const run = getRun();
      clear(el.fitSelect);
      if (fits.length === 0) {
        el.fitSelect.append(h('option', { value: '' }, 'none yet'));
        el.fitSelect.disabled = true;
        showStatus(h('p', { class: 'empty' }, run && run.schedule && run.schedule.stage
          ? `No fit yet: the run is at stage “${String(run.schedule.stage).replace(/_/g, ' ')}”. The fit appears here when its window is complete.`
          : 'No fit yet.'));
        el.fitBody.hidden = true;
        plots.clear();
        return;
      }
      el.fitSelect.disabled = false;
      const target = targetFit(fits, run, chosen);
      for (const f of fits) {
        el.fitSelect.append(h('option', { value: f.id, selected: f.id === target }, fitOptionLabel(f)));
      }
      if (target !== shown) await loadFit(target);
    } catch (err) {
      if (!isAbort(err)) onError(err);
    }
  }

  async function loadFit(fid) {
    const mine = ++fitSeq;
    shown = fid;
    try {
      const fit = await data.fit(fid);
      if (mine !== fitSeq) return;
      drawWarnings(el.warnings, fit.status === 'ok' ? fit : null);
      if (fit.status !== 'ok') {
        setNominal(null);
        plots.clear();
        el.fitBody.hidden = true;
        showStatus(fitProblem(fit));
        dbg.fit = { id: fid, status: fit.status };
        return;
      }
      const { series, fallback } = await data.series(fid, fit);
      el.seriesNote.textContent = fallback ? 'This server has no fit series route: the nominal curve is not shown.' : '';
      if (mine !== fitSeq) return;
      showStatus(fitSummary(fit));
      el.fitBody.hidden = false;
      setNominal(series.nominal_series);
      plots.draw(fit, series);
      drawFitTables(el, fit);
      dbg.fit = { id: fid, status: fit.status, verdict: fit.verdict && fit.verdict.result,
        warnings: (fit.warnings || []).map((w) => w.code) };
    } catch (err) {
      if (!isAbort(err)) onError(err);
    }
  }

  return {
    loadFits,
    /** The user picked fit fid in the selector (null: none). */
    choose(fid) {
      chosen = fid;
      loadFit(chosen);
    },
    /** Redraws the fit's time plots (the notes changed). */
    redrawNotes: () => plots.redraw(),
    destroy: () => plots.destroy(),
  };
}
