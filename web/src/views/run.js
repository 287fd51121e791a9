// #/runs/ID — one run: header (gyro, table, stage, progress, verdict), live θx/θy plots fed by
// the server's event stream (GET api/v1/runs/ID/live, SSE), the phase portrait, and the
// selected fit: data and nominal curve over days 2–3, day-3 residuals, Allan deviation and the
// Table-1 statistics with coefficients and standard errors.
//
// The parts live in views/run/: data.js (the requests), prepare.js (the plot data and texts,
// pure), layout.js (the page), header.js, live_plots.js (the live plots, their buffer and
// zoom), live_stream.js (the event stream), gaps_view.js (the holes), fit_view.js with
// fit_plots.js, fit_tables.js and warnings_view.js (the fit card), lifecycle_view.js (finish,
// abort, archive, delete, restore, metadata and notes; the notes are marked on the time
// plots), signoff_view.js (the QA sign-off). This function wires them.

import { isAbort, ApiError } from '../api.js';
import { h, clear } from '../dom.js';
import { dbg } from '../state.js';
import { runData } from './run/data.js';
import { buildLayout } from './run/layout.js';
import { drawHeader } from './run/header.js';
import { createLivePlots } from './run/live_plots.js';
import { startLiveStream } from './run/live_stream.js';
import { createGapsView } from './run/gaps_view.js';
import { createFitView } from './run/fit_view.js';
import { createLifecycleView } from './run/lifecycle_view.js';
import { latestFitKey } from './run/prepare.js';
import { createSignoffView } from './run/signoff_view.js';

export function renderRun(root, { id }, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const data = runData(id, signal);
  const onError = (err) => ctx.error(err);
  let stream = null;
  let run = null;
  let fitKey; // undefined until the first run answer: then the fits are loaded once
  const live = {
    state: 'idle', detail: '', events: 0, pushedPoints: 0, refetches: 0, lastT: null, points: 0,
    connections: 0,
  };
  dbg.live = live;

  // The layout's handlers call livePlots and fitView, built after it (from its elements).
  const el = buildLayout(root, id, {
    onResetZoom: () => livePlots.resetZoom(),
    onFitSelect: (fid) => fitView.choose(fid),
  });
  const gapsView = createGapsView({
    container: el.gaps, data, onError, onLoaded: () => livePlots.redrawGaps(),
  });
  let notes = null;
  const getNotes = () => notes;
  const livePlots = createLivePlots({ el, id, data, signal, live, getGaps: gapsView.current, getNotes, onError });
  const signoffView = createSignoffView({ container: el.signoff, id, signal, onError });
  const fitView = createFitView({
    el, data, getRun: () => run, setNominal: (n) => livePlots.setNominal(n), onError, getNotes,
  });
  const lifecycleView = createLifecycleView({
    el, data, onError,
    onChanged: async () => onRun(await data.run()),
    onNotes: (n) => {
      notes = n;
      dbg.notes = n.length;
      livePlots.redrawGaps();
      fitView.redrawNotes();
    },
  });

  // A run answer (the first load or a pushed `run` event): header, holes, and the fits when
  // the latest fit changed.
  function onRun(r) {
    run = r;
    drawHeader(el.header, r);
    lifecycleView.draw(r);
    signoffView.draw(r);
    gapsView.load(r);
    const key = latestFitKey(r);
    if (key !== fitKey) {
      fitKey = key;
      fitView.loadFits();
    }
  }

  (async () => {
    try {
      const [r, samples] = await Promise.all([data.run(), data.fullRange()]);
      livePlots.setSamples(samples);
      onRun(r);
      lifecycleView.loadNotes();
      stream = startLiveStream({
        el, live, url: () => data.liveUrl(livePlots.after(run)), onSamples: (d) => livePlots.append(d), onRun,
        getRun: () => run,
      });
      dbg.ready = true;
    } catch (err) {
      if (isAbort(err)) return;
      if (err instanceof ApiError && err.status === 404) {
        clear(el.header).append(h('h1', {}, 'Not found'), h('p', {}, `There is no run ${id}. `, h('a', { href: '#/runs' }, 'Back to the runs.')));
        return;
      }
      ctx.error(err);
    }
  })();

  return () => {
    controller.abort();
    if (stream) stream.stop();
    livePlots.destroy();
    fitView.destroy();
    dbg.fit = null;
  };
}
