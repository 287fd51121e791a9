// #/runs/ID — one run: header (gyro, table, stage, progress, verdict), live θx/θy plots fed by
// the server's event stream (GET api/v1/runs/ID/live, SSE), the phase portrait, and the
// selected fit: data and nominal curve over days 2–3, day-3 residuals, Allan deviation and the
// Table-1 statistics with coefficients and standard errors.
//
// Holes (GET api/v1/runs/ID/gaps) are shaded on the θx/θy plots and summed up under them;
// fetched with the run and again when its sample count changed (at most every GAPS_REFRESH_MS).
//
// Live data: the full range is loaded decimated once, then pushed samples are appended. The
// browser keeps at most LIVE_MAX points: past that the decimated full range is fetched again
// (and pushed points newer than it kept). Zooming (drag on a plot) shows that range at full
// detail from the server; double-click or "Reset zoom" returns to the live view.

import { api, apiUrl, authHeaders, isAbort, ApiError } from '../api.js';
import {
  h, clear, fmtTime, fmtDuration, fmtNum, fmtSe, fmtPct, verdictBadge, stageBadge, progressBar,
  kvTable, dataTable,
} from '../dom.js';
import { LiveStream } from '../sse.js';
import { Plot, COLORS, timeOptions, joinSeries, phaseOptions, allanPlot, gapBandsHook } from '../plots.js';
import { summarizeGaps } from '../gaps.js';
import { dbg } from '../state.js';

const FULL_POINTS = 4000; // decimated points for the full range (each is a min or a max)
const LIVE_EVENT_POINTS = 2000; // per pushed event, decimated by the server
const LIVE_MAX = 30000; // most points kept in the browser before re-fetching the full range
const ZOOM_POINTS = 3000;
const SERIES_POINTS = 2000;
const SIDEREAL_RAD_S = 7.2921150e-5;
const GAPS_REFRESH_MS = 30000;
const GAPS_LISTED = 20; // holes listed in the table (the longest first)
// Durations under 10 s with 3 significant digits (fmtDuration rounds 0.15 s to one decimal).
const fmtSpan = (s) => (Number.isFinite(s) && Math.abs(s) < 10 ? `${fmtNum(s, 3)} s` : fmtDuration(s));

export function renderRun(root, { id }, ctx) {
  const controller = new AbortController();
  const signal = controller.signal;
  const plots = [];
  let stream = null;
  let run = null;
  let latestFitKey; // undefined until the first run answer: then the fits are loaded once
  let chosenFit = null; // a fit the user picked; null: follow the run's latest
  let shownFit = null;
  let nominal = null; // {t, theta_x, theta_y} of the shown fit, for the phase portrait
  let zoom = null; // {min, max} while zoomed
  let drawPending = false;
  let refetching = false;
  let gaps = null; // the last gaps answer
  let gapsSamples = -1; // the run's sample count when it was fetched
  let gapsFetchedAt = 0;
  let gapsLoading = false;
  const buf = { t: [], x: [], y: [] };
  const live = {
    state: 'idle', detail: '', events: 0, pushedPoints: 0, refetches: 0, lastT: null, points: 0,
    connections: 0,
  };
  dbg.live = live;

  const el = {
    header: h('section', { class: 'card run-header' }, h('p', { class: 'muted' }, `Loading run ${id}…`)),
    liveState: h('span', { class: 'live-state', 'data-live-state': 'idle' }, 'connecting…'),
    liveInfo: h('span', { class: 'muted' }),
    resetZoom: h('button', { type: 'button', hidden: true, onclick: () => resetZoom() }, 'Reset zoom'),
    plotX: h('div', { id: 'plot-live-x' }),
    plotY: h('div', { id: 'plot-live-y' }),
    gaps: h('div', { id: 'run-gaps', class: 'run-gaps' }),
    phase: h('div', { id: 'plot-phase' }),
    phaseNote: h('p', { class: 'muted small' }),
    fitSelect: h('select', { id: 'fit-select', onchange: (e) => { chosenFit = Number(e.target.value) || null; loadFit(chosenFit); } }),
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
    h('section', { class: 'card' },
      h('div', { class: 'card-head' }, h('h2', {}, 'Angles (live)'),
        h('div', { class: 'live-bar' }, el.liveState, el.liveInfo, el.resetZoom)),
      h('p', { class: 'muted small' }, 'Inner axis θx and outer axis θy, whole run, UTC. Drag to zoom (full detail), double-click to return to the live view.'),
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

  // ---- live plots ---------------------------------------------------------------------
  const liveHooks = {
    drawClear: [gapBandsHook(() => (gaps ? gaps.gaps : null))],
    setSelect: [(u) => {
      if (u.select.width > 4) {
        const min = u.posToVal(u.select.left, 'x');
        const max = u.posToVal(u.select.left + u.select.width, 'x');
        zoomTo(min, max);
      }
      u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    }],
  };
  const liveCursor = { drag: { x: true, y: false, setScale: false } };
  const px = new Plot(el.plotX, 'live_x', timeOptions({
    yLabel: 'θx (°)', height: 220, syncKey: `run-${id}`, hooks: liveHooks, cursor: liveCursor,
    series: [{ label: 'θx (°)', color: COLORS.x, decimals: 5 }],
  }), [[], []]);
  const py = new Plot(el.plotY, 'live_y', timeOptions({
    yLabel: 'θy (°)', height: 220, syncKey: `run-${id}`, hooks: liveHooks, cursor: liveCursor,
    series: [{ label: 'θy (°)', color: COLORS.y, decimals: 5 }],
  }), [[], []]);
  const phase = new Plot(el.phase, 'phase', phaseOptions(), [null, [[], []], [[], []]], { aspect: 0.9 });
  plots.push(px, py, phase);
  for (const p of [px, py]) p.u.over.addEventListener('dblclick', () => resetZoom());

  function scheduleDraw() {
    if (drawPending) return;
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      if (signal.aborted) return;
      drawLive();
    });
  }

  function drawLive() {
    live.points = buf.t.length;
    live.lastT = buf.t.length ? buf.t[buf.t.length - 1] : live.lastT;
    if (!zoom) {
      px.setData([buf.t, buf.x]);
      py.setData([buf.t, buf.y]);
    }
    phase.setData([null, [buf.x, buf.y], nominal ? [nominal.theta_x, nominal.theta_y] : [[], []]]);
    el.phaseNote.textContent = nominal
      ? 'Whole run (live) and the nominal curve of the shown fit (dashed).'
      : 'Whole run (live); the nominal curve appears once a fit exists.';
    el.liveInfo.textContent = buf.t.length
      ? `${buf.t.length.toLocaleString('en')} points shown · last sample ${fmtTime(buf.t[buf.t.length - 1])} UTC`
      : 'no samples yet';
    el.plotX.dataset.lastT = String(live.lastT ?? '');
  }

  function appendSamples(d) {
    const t = d.t || []; const x = d.theta_x || []; const y = d.theta_y || [];
    let added = 0;
    for (let i = 0; i < t.length; i += 1) {
      if (buf.t.length && !(t[i] > buf.t[buf.t.length - 1])) continue; // only newer, in order
      buf.t.push(t[i]); buf.x.push(x[i]); buf.y.push(y[i]);
      added += 1;
    }
    live.pushedPoints += added;
    if (buf.t.length > LIVE_MAX) refetchFull();
    if (added) scheduleDraw();
  }

  async function refetchFull() {
    if (refetching) return;
    refetching = true;
    try {
      const d = await api(`api/v1/runs/${id}/samples`, { params: { max_points: FULL_POINTS }, signal });
      const fetchedLast = d.t.length ? d.t[d.t.length - 1] : -Infinity;
      // keep what was pushed after the fetched range (it may have arrived meanwhile)
      let k = buf.t.length;
      while (k > 0 && buf.t[k - 1] > fetchedLast) k -= 1;
      const tail = { t: buf.t.slice(k), x: buf.x.slice(k), y: buf.y.slice(k) };
      buf.t = d.t.concat(tail.t); buf.x = d.theta_x.concat(tail.x); buf.y = d.theta_y.concat(tail.y);
      live.refetches += 1;
      scheduleDraw();
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    } finally {
      refetching = false;
    }
  }

  let zoomSeq = 0;
  async function zoomTo(min, max) {
    if (!(max > min)) return;
    zoom = { min, max };
    const mine = ++zoomSeq;
    el.resetZoom.hidden = false;
    for (const p of [px, py]) p.u.setScale('x', { min, max });
    try {
      const d = await api(`api/v1/runs/${id}/samples`, {
        params: { from: min, to: max, max_points: ZOOM_POINTS }, signal,
      });
      if (mine !== zoomSeq || !zoom) return;
      px.setData([d.t, d.theta_x], false);
      py.setData([d.t, d.theta_y], false);
      for (const p of [px, py]) p.u.setScale('x', { min, max });
      el.liveInfo.textContent = `zoomed: ${fmtTime(min)} – ${fmtTime(max)} UTC, ${d.t.length.toLocaleString('en')} of ${Number(d.source_count).toLocaleString('en')} samples${d.decimated ? ' (decimated)' : ''}; live view paused`;
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    }
  }

  function resetZoom() {
    if (!zoom) return;
    zoom = null;
    zoomSeq += 1;
    el.resetZoom.hidden = true;
    drawLive();
  }

  function setLiveState(state, detail = '') {
    live.state = state;
    live.detail = detail;
    live.connections = stream ? stream.connections : 0;
    const labels = {
      connecting: 'connecting…', open: '● live', retrying: 'reconnecting…', closed: 'stream closed',
      unsupported: 'no live stream on this server', unauthorized: 'live stream: token needed', idle: '',
    };
    el.liveState.textContent = labels[state] || state;
    el.liveState.dataset.liveState = state;
    el.liveState.title = detail;
  }

  function startStream() {
    stream = new LiveStream({
      url: () => apiUrl(`api/v1/runs/${id}/live`, {
        after: buf.t.length ? buf.t[buf.t.length - 1] : (run && run.last_t) || '',
        max_points: LIVE_EVENT_POINTS,
      }),
      headers: authHeaders,
      onState: setLiveState,
      onEvent: (ev) => {
        let data;
        try {
          data = JSON.parse(ev.data);
        } catch {
          return; // a malformed event is skipped, the stream goes on
        }
        live.events += 1;
        if (ev.type === 'samples') appendSamples(data);
        else if (ev.type === 'run') onRun(data);
      },
    });
    stream.start();
  }

  // ---- holes ----------------------------------------------------------------------------
  async function loadGaps(force = false) {
    if (gapsLoading || !run) return;
    const samples = Number(run.samples || 0);
    if (!force && (samples === gapsSamples || Date.now() - gapsFetchedAt < GAPS_REFRESH_MS)) return;
    gapsLoading = true;
    try {
      const g = await api(`api/v1/runs/${id}/gaps`, { signal });
      gaps = g;
      gapsSamples = samples;
      gapsFetchedAt = Date.now();
      dbg.gaps = g;
      drawGaps();
      for (const p of [px, py]) p.u.redraw(false);
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    } finally {
      gapsLoading = false;
    }
  }

  function drawGaps() {
    const sum = summarizeGaps(gaps);
    el.gaps.dataset.gaps = String(sum.count);
    if (!gaps || !sum.count) {
      clear(el.gaps).append(h('p', { class: 'muted small' }, gaps && gaps.samples > 1
        ? `No holes: no two consecutive samples more than ${fmtSpan(gaps.threshold_s)} apart.`
        : ''));
      return;
    }
    const longest = gaps.gaps.slice().sort((a, b) => b.missing_s - a.missing_s).slice(0, GAPS_LISTED);
    clear(el.gaps).append(
      h('p', { class: 'small' },
        h('strong', {}, `${sum.count.toLocaleString('en')}${sum.truncated ? '+' : ''} hole${sum.count === 1 ? '' : 's'}`),
        ` (shaded), ${fmtSpan(sum.totalMissingS)} missing in total, the longest ${fmtSpan(sum.longestS)}`,
        h('span', { class: 'muted' }, ` · a hole: consecutive samples more than ${fmtSpan(gaps.threshold_s)} apart (1.5 × the ${fmtSpan(gaps.interval_s)} interval)`),
        sum.truncated ? h('span', { class: 'muted' }, ` · listed up to ${fmtTime(gaps.complete_through)} UTC`) : null),
      dataTable(['from (UTC)', 'to (UTC)', 'missing', '≈ samples'], longest.map((g) => [
        fmtTime(g.from), fmtTime(g.to), fmtSpan(g.missing_s), Number(g.missing_samples_est).toLocaleString('en'),
      ]), 'data small'),
      ...(sum.count > GAPS_LISTED ? [h('p', { class: 'muted small' }, `The ${GAPS_LISTED} longest are listed.`)] : []),
    );
  }

  // ---- header ---------------------------------------------------------------------------
  function onRun(r) {
    run = r;
    drawHeader();
    loadGaps();
    const f = r.latest_fit;
    const key = f ? `${f.id}:${f.created_at}:${f.stale}` : null;
    if (key !== latestFitKey) {
      latestFitKey = key;
      loadFits();
    }
  }

  function drawHeader() {
    const r = run;
    const s = r.schedule || {};
    const f = r.latest_fit;
    const nw = s.next_window;
    clear(el.header).append(
      h('div', { class: 'card-head' },
        h('h1', {}, `Run #${r.id} `, h('span', { class: 'muted' }, '· gyro '),
          h('a', { href: `#/gyros/${encodeURIComponent(r.gyro.serial)}` }, r.gyro.serial),
          r.gyro.model ? h('span', { class: 'muted' }, ` (${r.gyro.model})`) : null,
          h('span', { class: 'muted' }, ' · table '), r.table ? r.table.name : '—'),
        h('div', { class: 'head-badges' }, h('span', { class: `status status-${r.status}` }, r.status),
          stageBadge(s.stage || r.stage), verdictBadge(r.verdict, { status: f && f.status }))),
      h('div', { class: 'run-progress' }, progressBar(s.progress)),
      h('div', { class: 'grid-3 kv-grid' },
        kvTable([
          ['First sample', `${fmtTime(r.first_t)} UTC`],
          ['Last sample', `${fmtTime(r.last_t)} UTC`],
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

  function nextWindowText(nw) {
    const parts = [];
    if (nw.key) parts.push(nw.key);
    if (Number.isFinite(nw.completes_at_data_h)) parts.push(`complete at ${fmtNum(nw.completes_at_data_h, 3)} h of data`);
    if (Number.isFinite(nw.eta_wall_s)) parts.push(`in ${fmtDuration(nw.eta_wall_s)} at the current rate`);
    return parts.join(' · ') || '—';
  }

  // ---- fits -----------------------------------------------------------------------------
  let fitsSeq = 0;
  async function loadFits() {
    const mine = ++fitsSeq;
    try {
      const r = await api(`api/v1/runs/${id}/fits`, { signal });
      if (mine !== fitsSeq) return;
      const fits = (r.fits || []).slice().sort((a, b) => b.id - a.id);
      clear(el.fitSelect);
      if (fits.length === 0) {
        el.fitSelect.append(h('option', { value: '' }, 'none yet'));
        el.fitSelect.disabled = true;
        showFitStatus(h('p', { class: 'empty' }, run && run.schedule && run.schedule.stage
          ? `No fit yet: the run is at stage “${String(run.schedule.stage).replace(/_/g, ' ')}”. The fit appears here when its window is complete.`
          : 'No fit yet.'));
        el.fitBody.hidden = true;
        clearFitPlots();
        return;
      }
      el.fitSelect.disabled = false;
      const latest = run && run.latest_fit ? run.latest_fit.id : fits[0].id;
      const target = chosenFit && fits.some((f) => f.id === chosenFit) ? chosenFit : latest;
      for (const f of fits) {
        el.fitSelect.append(h('option', { value: f.id, selected: f.id === target },
          `#${f.id} · ${f.window_key || ''} · ${f.trigger} · ${f.status}${f.verdict ? ` · ${f.verdict}` : ''}${f.warnings ? ` · ${f.warnings} warning${f.warnings > 1 ? 's' : ''}` : ''}${f.stale ? ' · stale' : ''}${f.current === false ? ' · superseded' : ''}`));
      }
      if (target !== shownFit) await loadFit(target);
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    }
  }

  function showFitStatus(node) {
    clear(el.fitStatus);
    if (node) el.fitStatus.append(node);
  }

  // What the record holds that the fit and verdict handled (glitches, level shifts, an unsettled
  // warm-up, structure left in the residuals; core/METHOD.md §6), and why the verdict is worse
  // than its checks. Hidden for a clean record.
  function showWarnings(fit) {
    const ws = (fit && Array.isArray(fit.warnings)) ? fit.warnings : [];
    const reasons = (fit && fit.verdict && Array.isArray(fit.verdict.reasons)) ? fit.verdict.reasons : [];
    clear(el.warnings);
    el.warnings.hidden = ws.length === 0 && reasons.length === 0;
    if (el.warnings.hidden) return;
    el.warnings.append(h('h3', {}, `Warnings (${ws.length})`),
      h('ul', {}, ...ws.map((w) => h('li', { 'data-code': w.code },
        h('strong', {}, String(w.code).replace(/_/g, ' ')), ': ', String(w.message || ''),
        Number.isFinite(w.from) ? ` (at ${fmtTime(w.from)} UTC)` : ''))),
      ...reasons.map((r) => h('p', { class: 'reason' }, `Verdict: ${r}`)));
  }

  const fitPlots = {};
  let fitSeq = 0;
  async function loadFit(fid) {
    const mine = ++fitSeq;
    shownFit = fid;
    try {
      const fit = await api(`api/v1/fits/${fid}`, { signal });
      if (mine !== fitSeq) return;
      showWarnings(fit.status === 'ok' ? fit : null);
      if (fit.status !== 'ok') {
        nominal = null;
        scheduleDraw();
        clearFitPlots();
        el.fitBody.hidden = true;
        showFitStatus(fitProblem(fit));
        dbg.fit = { id: fid, status: fit.status };
        return;
      }
      const series = await loadSeries(fid, fit);
      if (mine !== fitSeq) return;
      showFitStatus(h('p', { class: 'fit-summary' }, verdictBadge(fit.verdict && fit.verdict.result), ' ',
        `fit #${fit.id} · ${fit.method} (${fit.model && fit.model.coordinates ? `${fit.model.coordinates} coordinates` : ''}) · ${fit.trigger} · window ${fit.window_key || '—'} · computed ${fmtTime(fit.created_at)} UTC${fit.stale ? ' · stale: new samples arrived in its window' : ''} · limits: ${fit.limits_source || '—'}`));
      el.fitBody.hidden = false;
      drawFit(fit, series);
      dbg.fit = { id: fid, status: fit.status, verdict: fit.verdict && fit.verdict.result,
        warnings: (fit.warnings || []).map((w) => w.code) };
    } catch (err) {
      if (!isAbort(err)) ctx.error(err);
    }
  }

  // The fit's series (data and nominal curve of days 2–3, residuals). Without the series route
  // (an older server) the data and residuals come from the samples and residuals routes and
  // there is no nominal curve.
  async function loadSeries(fid, fit) {
    try {
      const s = await api(`api/v1/fits/${fid}/series`, { signal });
      el.seriesNote.textContent = '';
      return s;
    } catch (err) {
      if (!(err instanceof ApiError) || err.status !== 404) throw err;
    }
    const w = fit.windows || {};
    const from = w.fit ? w.fit.from : null;
    const to = w.eval ? w.eval.to : null;
    const [raw, res] = await Promise.all([
      api(`api/v1/runs/${id}/samples`, { params: { from, to, max_points: SERIES_POINTS }, signal }),
      api(`api/v1/fits/${fid}/residuals`, { params: { max_points: SERIES_POINTS }, signal }),
    ]);
    el.seriesNote.textContent = 'This server has no fit series route: the nominal curve is not shown.';
    return { raw_series: raw, nominal_series: null, residual_series: res };
  }

  function fitProblem(fit) {
    const rows = [['Status', fit.status.replace(/_/g, ' ')]];
    const msg = (fit.error && (fit.error.message || fit.error)) || fit.message;
    if (msg) rows.push(['Reason', String(msg)]);
    for (const key of ['fit', 'eval']) {
      const w = fit.windows && fit.windows[key];
      if (w) rows.push([`${key === 'fit' ? 'Fit' : 'Evaluation'} window`, `${fmtTime(w.from)} – ${fmtTime(w.to)} · coverage ${fmtPct(w.coverage)}${Number.isFinite(w.gap_count) ? ` · ${w.gap_count} gaps` : ''}`]);
    }
    return h('div', {}, h('p', {}, verdictBadge(null, { status: fit.status }), ` fit #${fit.id} has no result.`), kvTable(rows));
  }

  function clearFitPlots() {
    for (const [k, p] of Object.entries(fitPlots)) { p.destroy(); delete fitPlots[k]; }
    clear(el.allan).append(h('p', { class: 'empty' }, 'Appears once the run has a fit with a result.'));
    clear(el.allanTerms);
  }

  function fitPlot(key, container, name, opts, data) {
    if (fitPlots[key]) fitPlots[key].destroy();
    clear(container);
    fitPlots[key] = new Plot(container, name, opts, data);
  }

  function drawFit(fit, s) {
    const raw = s.raw_series; const nom = s.nominal_series; const res = s.residual_series;
    nominal = nom;
    scheduleDraw();
    const pair = (axis, color, label) => {
      const data = joinSeries([raw ? [raw.t, raw[axis]] : null, nom ? [nom.t, nom[axis]] : null]);
      return {
        data,
        opts: timeOptions({
          yLabel: `${label} (°)`, height: 240,
          series: [{ label: `${label} measured`, color, spanGaps: true, decimals: 5 },
            { label: `${label} nominal`, color: COLORS.nominal, width: 1.5, dash: [6, 4], spanGaps: true, decimals: 5 }],
        }),
      };
    };
    const px2 = pair('theta_x', COLORS.x, 'θx');
    const py2 = pair('theta_y', COLORS.y, 'θy');
    fitPlot('x', el.nomX, 'nominal_x', px2.opts, px2.data);
    fitPlot('y', el.nomY, 'nominal_y', py2.opts, py2.data);
    fitPlot('r', el.resid, 'residuals', timeOptions({
      yLabel: 'residual (″)', height: 240,
      series: [{ label: 'outer (θy) ″', color: COLORS.outer, decimals: 2 },
        { label: 'inner (θx) ″', color: COLORS.inner, decimals: 2 }],
    }), res ? [res.t, res.outer_arcsec, res.inner_arcsec] : [[], [], []]);

    const al = fit.allan || {};
    const curves = [];
    if (al.inner) curves.push({ label: 'inner', color: COLORS.inner, points: al.inner.points || [], band: true, confidence: al.inner.confidence });
    if (al.outer) curves.push({ label: 'outer', color: COLORS.outer, points: al.outer.points || [], band: true, confidence: al.outer.confidence });
    if (al.residual_inner) curves.push({ label: 'residual inner', color: COLORS.residualInner, points: al.residual_inner.points || [], dash: [4, 3] });
    if (al.residual_outer) curves.push({ label: 'residual outer', color: COLORS.residualOuter, points: al.residual_outer.points || [], dash: [4, 3] });
    const a = allanPlot(curves);
    fitPlot('allan', el.allan, 'allan', a.opts, a.data);
    drawTables(fit);
  }

  function drawTables(fit) {
    const r = fit.residuals || {};
    const lim = (fit.verdict && fit.verdict.limits) || {};
    const axisRow = (name, a, limit) => (a ? [name, fmtNum(a.mean_arcsec, 4), fmtNum(a.std_arcsec, 4),
      Number.isFinite(a.std_ci_low_arcsec) ? `${fmtNum(a.std_ci_low_arcsec, 4)} – ${fmtNum(a.std_ci_high_arcsec, 4)}` : '—',
      fmtNum(a.max_abs_arcsec, 4), Number(a.n || 0).toLocaleString('en'),
      Number.isFinite(a.n_effective) ? Math.round(a.n_effective).toLocaleString('en') : '—',
      Number.isFinite(limit) ? fmtNum(limit, 4) : '—'] : null);
    clear(el.table1).append(dataTable(
      ['Axis', 'mean ″', 'std ″', 'std 95 % ″', 'max |r| ″', 'n', 'n eff', 'limit ″'],
      [axisRow('inner θx', r.inner, lim.residual_std_inner_arcsec), axisRow('outer θy', r.outer, lim.residual_std_outer_arcsec)].filter(Boolean),
      'data table1'));

    const m = fit.model || {};
    const mi = m.inner || {}; const mo = m.outer || {};
    const se = (o, k) => fmtSe(o[k], o[`${k}_se`]);
    clear(el.coeffs).append(
      kvTable([
        ['ωd (rad/s)', se(m, 'omega_d_rad_s')],
        ['ωd / ωe', se(m, 'omega_d_over_sidereal')],
        ['ω (rad/s)', Number.isFinite(m.omega_rad_s) ? se(m, 'omega_rad_s') : null],
        ['σ = ζω (1/s)', se(m, 'sigma_per_s')],
        ['ζ', se(m, 'zeta')],
        ['t₀ (start of the fit window)', `${fmtTime(m.t0_unix_s)} UTC`],
      ].filter((row) => row[1] !== null)),
      dataTable(['', 'inner θx', '', 'outer θy'], [
        ['α0 (°)', se(mi, 'alpha0_deg'), 'β0 (°)', se(mo, 'beta0_deg')],
        ['α1 (°/h)', se(mi, 'alpha1_deg_per_h'), 'β1 (°/h)', se(mo, 'beta1_deg_per_h')],
        ['α2 (°)', se(mi, 'alpha2_deg'), 'β2 (°)', se(mo, 'beta2_deg')],
        ['φ1 (rad)', se(mi, 'phi_rad'), 'φ2 (rad)', se(mo, 'phi_rad')],
      ], 'data coeffs'),
      h('p', { class: 'muted small' }, 'θx = α0 + α1 t + α2 e^{σt} sin(ωd t + φ1), θy = β0 + β1 t + β2 e^{σt} cos(ωd t + φ2); ± standard errors under the noise model identified from the fit residuals (white, ARW, Gauss–Markov).'));

    const d = fit.drift || {};
    clear(el.drift).append(dataTable(['', 'inner', '', 'outer'], [
      ['a0 (°/h)', se(d, 'a0_deg_per_h'), 'b0 (°/h)', se(d, 'b0_deg_per_h')],
      ['a1 (1/h)', se(d, 'a1_per_h'), 'b1 (1/h)', se(d, 'b1_per_h')],
      ['a2 (1/h)', se(d, 'a2_per_h'), 'b2 (1/h)', se(d, 'b2_per_h')],
    ], 'data drift'),
    h('p', { class: 'muted small' }, 'ωdx = a0 + a1 θx + a2 θy, ωdy = b0 + b1 θx + b2 θy.'));

    const checks = (fit.verdict && fit.verdict.checks) || [];
    clear(el.checks).append(checks.length ? dataTable(['Check', 'value', '95 % interval', 'limit', 'verdict'],
      checks.map((c) => [String(c.name).replace(/_/g, ' '), fmtNum(c.value, 4),
        Number.isFinite(c.low) ? `${fmtNum(c.low, 4)} – ${fmtNum(c.high, 4)}` : '—', fmtNum(c.limit, 4), verdictBadge(c.verdict)]),
      'data checks') : h('p', { class: 'muted' }, 'No checks.'));

    // IEEE Std 952 noise terms fitted to the Allan variance: value ± SE, or "not identified" with
    // the reason as a tooltip.
    const al = fit.allan || {};
    const term = (a, k) => (Number.isFinite(a[k]) ? fmtSe(a[k], a[`${k}_se`])
      : h('span', { class: 'muted', title: a[`${k}_reason`] || '' }, 'not identified'));
    const terms = ['inner', 'outer'].filter((k) => al[k]).map((k) => [k,
      term(al[k], 'quantisation_arcsec'), term(al[k], 'arw_deg_per_sqrt_h'),
      Number.isFinite(al[k].bias_instability_deg_per_h)
        ? `${fmtSe(al[k].bias_instability_deg_per_h, al[k].bias_instability_deg_per_h_se)} (τ ${fmtNum(al[k].bias_instability_tau_s, 3)} s)`
        : term(al[k], 'bias_instability_deg_per_h'),
      term(al[k], 'rrw_deg_per_h_per_sqrt_h'), term(al[k], 'rate_ramp_deg_per_h2')]);
    clear(el.allanTerms).append(terms.length ? dataTable(['axis', 'Q (″)', 'ARW (°/√h)', 'bias instability (°/h)', 'RRW ((°/h)/√h)', 'ramp (°/h²)'], terms, 'data small') : null);

    const w = fit.windows || {};
    const wrow = (name, x) => (x ? [name, `${fmtTime(x.from, { seconds: false })} – ${fmtTime(x.to, { seconds: false })}`,
      Number(x.samples || 0).toLocaleString('en'), fmtPct(x.coverage),
      Number.isFinite(x.gap_count) ? String(x.gap_count) : '—', fmtDuration(x.longest_gap_s)] : null);
    const dg = fit.diagnostics || {};
    clear(el.windows).append(
      dataTable(['window', 'UTC', 'samples', 'coverage', 'gaps', 'longest gap'], [wrow('fit', w.fit), wrow('eval', w.eval)].filter(Boolean), 'data small'),
      kvTable([
        ['Converged', dg.converged === undefined ? '—' : (dg.converged ? `yes, ${dg.iterations} iterations` : 'no')],
        ['Start', dg.initialisation || '—'],
        ['Condition number', fmtNum(dg.condition_number, 4)],
        ['FFT ωd / ωe', Number.isFinite(dg.fft_omega_d_rad_s) ? fmtNum(dg.fft_omega_d_rad_s / SIDEREAL_RAD_S, 6) : '—'],
        ['Software', fit.software ? `${fit.software.name} ${fit.software.version}` : '—'],
      ]));
  }

  // ---- start ----------------------------------------------------------------------------
  (async () => {
    try {
      const [r, samples] = await Promise.all([
        api(`api/v1/runs/${id}`, { signal }),
        api(`api/v1/runs/${id}/samples`, { params: { max_points: FULL_POINTS }, signal }),
      ]);
      buf.t = samples.t.slice(); buf.x = samples.theta_x.slice(); buf.y = samples.theta_y.slice();
      drawLive();
      onRun(r);
      startStream();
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
    for (const p of plots) p.destroy();
    for (const p of Object.values(fitPlots)) p.destroy();
    dbg.fit = null;
  };
}
