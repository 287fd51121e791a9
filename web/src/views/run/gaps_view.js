// The run's holes (GET api/v1/runs/ID/gaps): fetched with the run and again when its sample
// count changed (at most every GAPS_REFRESH_MS), shaded on the live plots and summed up and
// listed under them.

import { h, clear, fmtTime, dataTable, zoneName } from '../../dom.js';
import { isAbort } from '../../api.js';
import { dbg } from '../../state.js';
import { summarizeGaps } from '../../gaps.js';
import { fmtSpan, gapsDue, longestGaps } from './prepare.js';

export const GAPS_REFRESH_MS = 30000;
export const GAPS_LISTED = 20; // holes listed in the table (the longest first)

/** The holes list in `container`. data: runData(); onLoaded(): new holes arrived (redraw the
 *  shading); onError(err): a failed request (not an abort). */
export function createGapsView({ container, data, onLoaded, onError }) {
  let gaps = null; // the last gaps answer
  const fetched = { samples: -1, fetchedAt: 0 }; // the run's sample count when it was fetched
  let loading = false;

  async function load(run, force = false) {
    if (loading || !run) return;
    const samples = Number(run.samples || 0);
    if (!gapsDue(fetched, samples, Date.now(), GAPS_REFRESH_MS, force)) return;
    loading = true;
    try {
      const g = await data.gaps();
      gaps = g;
      fetched.samples = samples;
      fetched.fetchedAt = Date.now();
      dbg.gaps = g;
      draw();
      onLoaded();
    } catch (err) {
      if (!isAbort(err)) onError(err);
    } finally {
      loading = false;
    }
  }

  function draw() {
    const sum = summarizeGaps(gaps);
    container.dataset.gaps = String(sum.count);
    if (!gaps || !sum.count) {
      clear(container).append(h('p', { class: 'muted small' }, gaps && gaps.samples > 1
        ? `No holes: no two consecutive samples more than ${fmtSpan(gaps.threshold_s)} apart.`
        : ''));
      return;
    }
    clear(container).append(
      h('p', { class: 'small' },
        h('strong', {}, `${sum.count.toLocaleString('en')}${sum.truncated ? '+' : ''} hole${sum.count === 1 ? '' : 's'}`),
        ` (shaded), ${fmtSpan(sum.totalMissingS)} missing in total, the longest ${fmtSpan(sum.longestS)}`,
        h('span', { class: 'muted' }, ` · a hole: consecutive samples more than ${fmtSpan(gaps.threshold_s)} apart (1.5 × the ${fmtSpan(gaps.interval_s)} interval)`),
        sum.truncated ? h('span', { class: 'muted' }, ` · listed up to ${fmtTime(gaps.complete_through)} ${zoneName()}`) : null),
      dataTable([`from (${zoneName()})`, `to (${zoneName()})`, 'missing', '≈ samples'], longestGaps(gaps, GAPS_LISTED).map((g) => [
        fmtTime(g.from), fmtTime(g.to), fmtSpan(g.missing_s), Number(g.missing_samples_est).toLocaleString('en'),
      ]), 'data small'),
      ...(sum.count > GAPS_LISTED ? [h('p', { class: 'muted small' }, `The ${GAPS_LISTED} longest are listed.`)] : []),
    );
  }

  return {
    load,
    /** The holes to shade ([{from, to}]), null before the first answer. */
    current: () => (gaps ? gaps.gaps : null),
  };
}
