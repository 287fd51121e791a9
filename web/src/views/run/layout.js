// The run page's skeleton: the cards and the elements the parts of the view draw into.

import { h, clear, zoneName } from '../../dom.js';

/** Empties root and builds the page of run `id`; returns its elements by name. onResetZoom:
 *  the "Reset zoom" button; onFitSelect(id | null): the fit selector changed. */
export function buildLayout(root, id, { onResetZoom, onFitSelect }) {
  const el = {
    header: h('section', { class: 'card run-header' }, h('p', { class: 'muted' }, `Loading run ${id}…`)),
    lifecycle: h('section', { class: 'card run-lifecycle', id: 'run-lifecycle' }),
    signoff: h('section', { class: 'card run-signoff', id: 'run-signoff' }),
    liveState: h('span', { class: 'live-state', 'data-live-state': 'idle' }, 'connecting…'),
    liveInfo: h('span', { class: 'muted' }),
    resetZoom: h('button', { type: 'button', hidden: true, onclick: () => onResetZoom() }, 'Reset zoom'),
    plotX: h('div', { id: 'plot-live-x' }),
    plotY: h('div', { id: 'plot-live-y' }),
    gaps: h('div', { id: 'run-gaps', class: 'run-gaps' }),
    phase: h('div', { id: 'plot-phase' }),
    phaseNote: h('p', { class: 'muted small' }),
    fitSelect: h('select', { id: 'fit-select', onchange: (e) => onFitSelect(Number(e.target.value) || null) }),
    fitStatus: h('div', { class: 'fit-status' }),
    fitBody: h('div', { class: 'fit-body', hidden: true }),
    warnings: h('div', { class: 'warnings-box', id: 'fit-warnings', hidden: true }),
    nomX: h('div', { id: 'plot-nominal-x' }),
    nomY: h('div', { id: 'plot-nominal-y' }),
    resid: h('div', { id: 'plot-residuals' }),
    allan: h('div', { id: 'plot-allan' }, h('p', { class: 'empty' }, 'Appears once the run has a fit.')),
    allanTerms: h('div'),
    table1: h('div'),
    coeffs: h('div'),
    drift: h('div'),
    checks: h('div'),
    windows: h('div'),
    seriesNote: h('p', { class: 'muted small' }),
  };

  clear(root).append(
    el.header,
    el.lifecycle,
    el.signoff,
    h('section', { class: 'card' },
      h('div', { class: 'card-head' }, h('h2', {}, 'Angles (live)'),
        h('div', { class: 'live-bar' }, el.liveState, el.liveInfo, el.resetZoom)),
      h('p', { class: 'muted small' }, `Inner axis θx and outer axis θy, whole run, ${zoneName()}. Drag to zoom (full detail), double-click to return to the live view.`),
      el.plotX, el.plotY, el.gaps),
    h('div', { class: 'grid-2' },
      h('section', { class: 'card' }, h('h2', {}, 'Phase portrait θx–θy'), el.phaseNote, el.phase),
      h('section', { class: 'card' }, h('h2', {}, 'Allan deviation'),
        h('p', { class: 'muted small' }, 'Drift rate minus the fitted drift model, days 2–3; bands: 95 % chi-square intervals (Greenhall EDF for the noise type at each τ).'),
        el.allan, el.allanTerms)),
    h('section', { class: 'card' },
      h('div', { class: 'card-head' }, h('h2', {}, 'Fit'), h('label', {}, 'Fit ', el.fitSelect)),
      el.fitStatus,
      el.warnings,
      el.fitBody),
  );
  el.fitBody.append(
    el.seriesNote,
    h('div', { class: 'grid-2' },
      h('div', {}, h('h3', {}, 'θx: data and nominal curve, days 2–3'), el.nomX),
      h('div', {}, h('h3', {}, 'θy: data and nominal curve, days 2–3'), el.nomY)),
    h('h3', {}, 'Day-3 residuals (″)'), el.resid,
    h('div', { class: 'grid-2' },
      h('div', {}, h('h3', {}, 'Table 1: residual statistics'), el.table1, h('h3', {}, 'Verdict checks'), el.checks),
      h('div', {}, h('h3', {}, 'Model coefficients'), el.coeffs)),
    h('div', { class: 'grid-2' },
      h('div', {}, h('h3', {}, 'Drift coefficients'), el.drift),
      h('div', {}, h('h3', {}, 'Windows'), el.windows)),
  );
  return el;
}
