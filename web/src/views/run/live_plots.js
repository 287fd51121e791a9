// The live θx/θy plots and the phase portrait, and the buffer behind them. The full range is
// loaded decimated once, then pushed samples are appended. The browser keeps at most LIVE_MAX
// points: past that the decimated full range is fetched again (and pushed points newer than it
// kept). Zooming (drag on a plot) shows that range at full detail from the server; double-click
// or "Reset zoom" returns to the live view. Holes are shaded under the series.

import { isAbort } from '../../api.js';
import { Plot, COLORS, timeOptions, phaseOptions, gapBandsHook, notesHooks, mergeHooks } from '../../plots.js';
import {
  bufferOf, appendNewer, mergeRefetched, selectionRange, phaseData, liveInfoText, zoomInfoText, streamAfter,
} from './prepare.js';

export const LIVE_MAX = 30000; // most points kept in the browser before re-fetching the full range

/** The live plots of run `id` in el.plotX / el.plotY / el.phase. data: runData(); live: the
 *  debug object (window.__dashboard.live) whose points, lastT, pushedPoints and refetches this
 *  keeps; getGaps() → the holes to shade ([{from, to}] or null); getNotes() → the run's notes to
 *  mark ([{t_from_s, t_to_s, text, author}] or null); onError(err): a failed request (not an
 *  abort). Nothing is drawn once signal is aborted. */
export function createLivePlots({ el, id, data, signal, live, getGaps, getNotes = () => null, onError }) {
  let buf = { t: [], x: [], y: [] };
  let nominal = null; // {t, theta_x, theta_y} of the shown fit
  let zoom = null; // {min, max} while zoomed
  let zoomSeq = 0;
  let drawPending = false;
  let refetching = false;

  const hooks = mergeHooks({
    drawClear: [gapBandsHook(getGaps)],
    setSelect: [(u) => {
      const range = selectionRange(u.select, (px) => u.posToVal(px, 'x'));
      if (range) zoomTo(range.min, range.max);
      u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    }],
  }, notesHooks(getNotes));
  const cursor = { drag: { x: true, y: false, setScale: false } };
  const anglePlot = (container, name, label, color) => new Plot(container, name, timeOptions({
    yLabel: label, height: 220, syncKey: `run-${id}`, hooks, cursor,
    series: [{ label, color, decimals: 5 }],
  }), [[], []]);
  const px = anglePlot(el.plotX, 'live_x', 'θx (°)', COLORS.x);
  const py = anglePlot(el.plotY, 'live_y', 'θy (°)', COLORS.y);
  const phase = new Plot(el.phase, 'phase', phaseOptions(), [null, [[], []], [[], []]], { aspect: 0.9 });
  for (const p of [px, py]) p.u.over.addEventListener('dblclick', () => resetZoom());

  function scheduleDraw() {
    if (drawPending) return;
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      if (signal.aborted) return;
      draw();
    });
  }

  function draw() {
    live.points = buf.t.length;
    live.lastT = buf.t.length ? buf.t[buf.t.length - 1] : live.lastT;
    if (!zoom) {
      px.setData([buf.t, buf.x]);
      py.setData([buf.t, buf.y]);
    }
    phase.setData(phaseData(buf, nominal));
    el.phaseNote.textContent = nominal
      ? 'Whole run (live) and the nominal curve of the shown fit (dashed).'
      : 'Whole run (live); the nominal curve appears once a fit exists.';
    el.liveInfo.textContent = liveInfoText(buf);
    el.plotX.dataset.lastT = String(live.lastT ?? '');
  }

  async function refetchFull() {
    if (refetching) return;
    refetching = true;
    try {
      const d = await data.fullRange();
      buf = mergeRefetched(buf, d); // keeps what was pushed meanwhile
      live.refetches += 1;
      scheduleDraw();
    } catch (err) {
      if (!isAbort(err)) onError(err);
    } finally {
      refetching = false;
    }
  }

  async function zoomTo(min, max) {
    if (!(max > min)) return;
    zoom = { min, max };
    const mine = ++zoomSeq;
    el.resetZoom.hidden = false;
    for (const p of [px, py]) p.u.setScale('x', { min, max });
    try {
      const d = await data.zoomRange(min, max);
      if (mine !== zoomSeq || !zoom) return;
      px.setData([d.t, d.theta_x], false);
      py.setData([d.t, d.theta_y], false);
      for (const p of [px, py]) p.u.setScale('x', { min, max });
      el.liveInfo.textContent = zoomInfoText(min, max, d);
    } catch (err) {
      if (!isAbort(err)) onError(err);
    }
  }

  function resetZoom() {
    if (!zoom) return;
    zoom = null;
    zoomSeq += 1;
    el.resetZoom.hidden = true;
    draw();
  }

  return {
    /** Replaces the buffer with a samples answer (the first load) and draws at once. */
    setSamples(d) {
      buf = bufferOf(d);
      draw();
    },
    /** Appends pushed samples (only newer ones); re-fetches the full range past LIVE_MAX. */
    append(d) {
      const added = appendNewer(buf, d);
      live.pushedPoints += added;
      if (buf.t.length > LIVE_MAX) refetchFull();
      if (added) scheduleDraw();
    },
    /** The nominal curve of the shown fit on the phase portrait (null: none). */
    setNominal(n) {
      nominal = n;
      scheduleDraw();
    },
    /** Redraws the time plots (the holes or the notes changed). */
    redrawGaps() {
      for (const p of [px, py]) p.u.redraw(false);
    },
    resetZoom,
    /** Where the event stream should resume (prepare.js streamAfter). */
    after: (run) => streamAfter(buf, run),
    destroy() {
      for (const p of [px, py, phase]) p.destroy();
    },
  };
}
