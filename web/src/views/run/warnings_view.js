// The warnings list of the shown fit.

import { h, clear, fmtTime, zoneName } from '../../dom.js';

/** What the record holds that the fit and verdict handled (glitches, level shifts, an unsettled
 *  warm-up, structure left in the residuals; core/METHOD.md §6), and why the verdict is worse
 *  than its checks, into container. Hidden for a clean record and for fit null. */
export function drawWarnings(container, fit) {
  const ws = (fit && Array.isArray(fit.warnings)) ? fit.warnings : [];
  const reasons = (fit && fit.verdict && Array.isArray(fit.verdict.reasons)) ? fit.verdict.reasons : [];
  clear(container);
  container.hidden = ws.length === 0 && reasons.length === 0;
  if (container.hidden) return;
  container.append(h('h3', {}, `Warnings (${ws.length})`),
    h('ul', {}, ...ws.map((w) => h('li', { 'data-code': w.code },
      h('strong', {}, String(w.code).replace(/_/g, ' ')), ': ', String(w.message || ''),
      Number.isFinite(w.from) ? ` (at ${fmtTime(w.from)} ${zoneName()})` : ''))),
    ...reasons.map((r) => h('p', { class: 'reason' }, `Verdict: ${r}`)));
}
