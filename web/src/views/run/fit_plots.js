// The plots of the shown fit: data and nominal curve of each axis over days 2–3, the day-3
// residuals and the Allan deviation (core/METHOD.md §7). Each is rebuilt when the fit changes.

import { h, clear } from '../../dom.js';
import { Plot, COLORS, timeOptions, joinSeries, allanPlot, notesHooks } from '../../plots.js';
import { fitPairTables, residualData, allanCurves } from './prepare.js';

/** Options and data of the data-and-nominal plot of one axis ('theta_x' | 'theta_y'). */
function nominalPlot(raw, nom, axis, color, label, getNotes) {
  return {
    data: joinSeries(fitPairTables(raw, nom, axis)),
    opts: timeOptions({
      yLabel: `${label} (°)`, height: 240, hooks: notesHooks(getNotes),
      series: [{ label: `${label} measured`, color, spanGaps: true, decimals: 5 },
        { label: `${label} nominal`, color: COLORS.nominal, width: 1.5, dash: [6, 4], spanGaps: true, decimals: 5 }],
    }),
  };
}

/** Options of the residual plot (″; outer first, as Table 1 of the paper). */
function residualOptions(getNotes) {
  return timeOptions({
    yLabel: 'residual (″)', height: 240, hooks: notesHooks(getNotes),
    series: [{ label: 'outer (θy) ″', color: COLORS.outer, decimals: 2 },
      { label: 'inner (θx) ″', color: COLORS.inner, decimals: 2 }],
  });
}

/** The fit plots in el.nomX, el.nomY, el.resid and el.allan (el.allanTerms is emptied with
 *  them); the time plots mark getNotes() (the run's notes, notes.js). */
export function createFitPlots(el, getNotes = () => null) {
  const plots = {};

  function put(key, container, name, opts, data) {
    if (plots[key]) plots[key].destroy();
    clear(container);
    plots[key] = new Plot(container, name, opts, data);
  }

  function destroy() {
    for (const [k, p] of Object.entries(plots)) { p.destroy(); delete plots[k]; }
  }

  return {
    /** Draws fit (the fit JSON) with its series {raw_series, nominal_series, residual_series}. */
    draw(fit, s) {
      const raw = s.raw_series; const nom = s.nominal_series; const res = s.residual_series;
      const x = nominalPlot(raw, nom, 'theta_x', COLORS.x, 'θx', getNotes);
      const y = nominalPlot(raw, nom, 'theta_y', COLORS.y, 'θy', getNotes);
      put('x', el.nomX, 'nominal_x', x.opts, x.data);
      put('y', el.nomY, 'nominal_y', y.opts, y.data);
      put('r', el.resid, 'residuals', residualOptions(getNotes), residualData(res));
      const a = allanPlot(allanCurves(fit.allan, COLORS));
      put('allan', el.allan, 'allan', a.opts, a.data);
    },
    /** Redraws the time plots (the notes changed). */
    redraw() {
      for (const k of ['x', 'y', 'r']) if (plots[k]) plots[k].u.redraw(false);
    },
    /** Removes the plots (a fit without a result, or none). */
    clear() {
      destroy();
      clear(el.allan).append(h('p', { class: 'empty' }, 'Appears once the run has a fit with a result.'));
      clear(el.allanTerms);
    },
    destroy,
  };
}
