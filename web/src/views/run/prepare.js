// The run view's data preparation: what the plots, the lists and the live buffer are made of,
// from the API's answers. Pure functions (no DOM, no uPlot, no requests), so node can test them
// (tests/web/run_prepare_test.mjs).

import { fmtDuration, fmtNum, fmtTime, zoneName } from '../../dom.js';

/** Sidereal rate ωe (rad/s), the unit of ωd / ωe (core/METHOD.md §1). */
export const SIDEREAL_RAD_S = 7.2921150e-5;

/** Durations under 10 s with 3 significant digits (fmtDuration rounds 0.15 s to one decimal). */
export const fmtSpan = (s) => (Number.isFinite(s) && Math.abs(s) < 10 ? `${fmtNum(s, 3)} s` : fmtDuration(s));

/** A live buffer {t, x, y} of a samples answer {t, theta_x, theta_y} (copies). */
export function bufferOf(d) {
  return { t: d.t.slice(), x: d.theta_x.slice(), y: d.theta_y.slice() };
}

/** Appends to buf the pushed samples d {t, theta_x, theta_y} that are newer than its last one,
 *  in order (an older or repeated time is skipped); returns how many were added. */
export function appendNewer(buf, d) {
  const t = d.t || []; const x = d.theta_x || []; const y = d.theta_y || [];
  let added = 0;
  for (let i = 0; i < t.length; i += 1) {
    if (buf.t.length && !(t[i] > buf.t[buf.t.length - 1])) continue; // only newer, in order
    buf.t.push(t[i]); buf.x.push(x[i]); buf.y.push(y[i]);
    added += 1;
  }
  return added;
}

/** The buffer after a re-fetch of the decimated full range d: d, then what buf holds after d's
 *  last time (samples pushed while the fetch was under way). buf is not changed. */
export function mergeRefetched(buf, d) {
  const fetchedLast = d.t.length ? d.t[d.t.length - 1] : -Infinity;
  let k = buf.t.length;
  while (k > 0 && buf.t[k - 1] > fetchedLast) k -= 1;
  return {
    t: d.t.concat(buf.t.slice(k)), x: d.theta_x.concat(buf.x.slice(k)), y: d.theta_y.concat(buf.y.slice(k)),
  };
}

/** The x range {min, max} of a drag selection {left, width} (canvas pixels) through posToVal,
 *  or null for a selection of 4 pixels or less (a click). */
export function selectionRange(select, posToVal) {
  if (!(select.width > 4)) return null;
  return { min: posToVal(select.left), max: posToVal(select.left + select.width) };
}

/** Mode-2 data of the phase portrait: the live buffer and the nominal curve of the shown fit. */
export function phaseData(buf, nominal) {
  return [null, [buf.x, buf.y], nominal ? [nominal.theta_x, nominal.theta_y] : [[], []]];
}

/** The line next to the live state: points shown and the last sample. */
export function liveInfoText(buf) {
  return buf.t.length
    ? `${buf.t.length.toLocaleString('en')} points shown · last sample ${fmtTime(buf.t[buf.t.length - 1])} ${zoneName()}`
    : 'no samples yet';
}

/** The line next to the live state while zoomed into [min, max] with the samples answer d. */
export function zoomInfoText(min, max, d) {
  return `zoomed: ${fmtTime(min)} – ${fmtTime(max)} ${zoneName()}, ${d.t.length.toLocaleString('en')} of ${Number(d.source_count).toLocaleString('en')} samples${d.decimated ? ' (decimated)' : ''}; live view paused`;
}

/** Whether the holes should be fetched again: forced, or the run's sample count changed and the
 *  last fetch is at least refreshMs old. state: {samples, fetchedAt} of the last fetch. */
export function gapsDue(state, samples, now, refreshMs, force = false) {
  return force || (samples !== state.samples && now - state.fetchedAt >= refreshMs);
}

/** The `limit` longest holes of a gaps answer, the longest first. */
export function longestGaps(answer, limit) {
  return ((answer && answer.gaps) || []).slice().sort((a, b) => b.missing_s - a.missing_s).slice(0, limit);
}

/** What identifies a run's latest fit (a new or restaled fit reloads the list); null without. */
export function latestFitKey(run) {
  const f = run && run.latest_fit;
  return f ? `${f.id}:${f.created_at}:${f.stale}` : null;
}

/** The fits of a fits answer, the newest (highest id) first. */
export function sortedFits(answer) {
  return ((answer && answer.fits) || []).slice().sort((a, b) => b.id - a.id);
}

/** The fit to show: the one the user chose while it is listed, else the run's latest, else the
 *  newest listed. fits: sortedFits(), non-empty. */
export function targetFit(fits, run, chosen) {
  const latest = run && run.latest_fit ? run.latest_fit.id : fits[0].id;
  return chosen && fits.some((f) => f.id === chosen) ? chosen : latest;
}

/** The label of a fit in the fit selector. */
export function fitOptionLabel(f) {
  return `#${f.id} · ${f.window_key || ''} · ${f.trigger} · ${f.status}${f.verdict ? ` · ${f.verdict}` : ''}${f.warnings ? ` · ${f.warnings} warning${f.warnings > 1 ? 's' : ''}` : ''}${f.stale ? ' · stale' : ''}${f.current === false ? ' · superseded' : ''}`;
}

/** The [t, y] tables of the data and nominal curve of one axis ('theta_x' | 'theta_y') of a fit
 *  series, for joinSeries (a missing series is null). */
export function fitPairTables(raw, nom, axis) {
  return [raw ? [raw.t, raw[axis]] : null, nom ? [nom.t, nom[axis]] : null];
}

/** Aligned data of the residual plot: [t, outer ″, inner ″], empty without residuals. */
export function residualData(res) {
  return res ? [res.t, res.outer_arcsec, res.inner_arcsec] : [[], [], []];
}

/** The curves of the Allan plot from a fit's `allan` object: the inner and outer deviations
 *  with their bands, then the residual ones (dashed), each only when present. colors: COLORS
 *  of plots.js (inner, outer, residualInner, residualOuter). */
export function allanCurves(allan, colors) {
  const al = allan || {};
  const curves = [];
  if (al.inner) curves.push({ label: 'inner', color: colors.inner, points: al.inner.points || [], band: true, confidence: al.inner.confidence });
  if (al.outer) curves.push({ label: 'outer', color: colors.outer, points: al.outer.points || [], band: true, confidence: al.outer.confidence });
  if (al.residual_inner) curves.push({ label: 'residual inner', color: colors.residualInner, points: al.residual_inner.points || [], dash: [4, 3] });
  if (al.residual_outer) curves.push({ label: 'residual outer', color: colors.residualOuter, points: al.residual_outer.points || [], dash: [4, 3] });
  return curves;
}

/** The FFT estimate of ωd in units of ωe (diagnostics.fft_omega_d_rad_s / SIDEREAL_RAD_S), null
 *  when the fit has none. */
export function fftOmegaOverSidereal(diagnostics) {
  const w = diagnostics && diagnostics.fft_omega_d_rad_s;
  return Number.isFinite(w) ? w / SIDEREAL_RAD_S : null;
}

/** Where the event stream resumes: after the buffer's last sample, else after the run's last
 *  sample, else '' (the server's default). */
export function streamAfter(buf, run) {
  return buf.t.length ? buf.t[buf.t.length - 1] : (run && run.last_t) || '';
}

/** The schedule's next window: its key, when it completes and the wall-clock time to it. */
export function nextWindowText(nw) {
  const parts = [];
  if (nw.key) parts.push(nw.key);
  if (Number.isFinite(nw.completes_at_data_h)) parts.push(`complete at ${fmtNum(nw.completes_at_data_h, 3)} h of data`);
  if (Number.isFinite(nw.eta_wall_s)) parts.push(`in ${fmtDuration(nw.eta_wall_s)} at the current rate`);
  else if (typeof nw.stalled_since === 'string') parts.push(`no ETA: stalled since ${nw.stalled_since.slice(11, 16)} UTC`);
  return parts.join(' · ') || '—';
}

/** The badge of a run's stream (its `stream` object in GET api/v1/runs/ID and the list) at wall
 *  time nowS (Unix seconds): {state, text}, or null for no badge (a finished run, or a server
 *  without `stream`). live → '● live'; stalled → 'stalled since HH:MM ZONE (age)', the age of
 *  the newest sample at nowS; idle (an open run without samples) → 'waiting for data'. */
export function streamBadge(stream, nowS) {
  if (!stream || typeof stream.state !== 'string' || stream.state === 'finished') return null;
  if (stream.state === 'live') return { state: 'live', text: '● live' };
  if (stream.state === 'idle') return { state: 'idle', text: 'waiting for data' };
  if (stream.state === 'stalled') {
    const since = Number.isFinite(stream.stalled_since_s) ? stream.stalled_since_s : stream.last_sample_wall_s;
    let age = Number.isFinite(stream.last_sample_age_s) ? stream.last_sample_age_s : NaN;
    if (Number.isFinite(since) && Number.isFinite(nowS)) age = Math.max(Number.isFinite(age) ? age : 0, nowS - since);
    const hhmm = Number.isFinite(since) ? fmtTime(since, { seconds: false }).slice(11) : '?';
    return { state: 'stalled', text: `stalled since ${hhmm} ${zoneName()} (${fmtDuration(age)})` };
  }
  return { state: stream.state, text: stream.state };
}

/** The run page's live label: while the event stream is connected (connState 'open') the
 *  run's stream badge (streamBadge; '● live' only while data arrive), else the connection's
 *  state text (connecting…, reconnecting…); '' for a finished run. */
export function liveLabel(connState, connText, stream, nowS) {
  if (stream && stream.state === 'finished') return { state: 'finished', text: '' };
  if (connState !== 'open') return { state: connState, text: connText };
  if (!stream) return { state: 'open', text: connText }; // a server without `stream`
  const b = streamBadge(stream, nowS);
  return b ? { state: b.state, text: b.text } : { state: 'open', text: '' };
}

/**
 * The early verdict of a run in evaluation (schedule.early_verdict, core/early_verdict.h) as
 * text: null when there is none or it is not computed yet ("pending"); otherwise
 * { level: 'ok' | 'at_risk' | 'stop', badge, summary, axes: [label, text][] } with P(fail) in
 * percent and, per axis, the std so far and the predicted end-of-window std with its 95 %
 * prediction interval against the limit.
 */
export function earlyVerdictInfo(ev) {
  if (!ev || ev.status !== 'ok' || !Number.isFinite(ev.p_fail)) return null;
  const pct = (p) => `${(100 * p).toFixed(p >= 0.99 || p < 0.01 ? 1 : 0)} %`;
  const level = ev.stop_recommended ? 'stop' : ev.at_risk ? 'at_risk' : 'ok';
  const badge = level === 'stop' ? 'stop recommended' : level === 'at_risk' ? 'at risk' : 'on track';
  const seen = Number.isFinite(ev.evaluated_fraction) ? ` · ${(100 * ev.evaluated_fraction).toFixed(0)} % of the evaluation window seen` : '';
  let summary = `${level === 'ok' ? 'P(fail)' : 'at risk: P(fail)'} ${pct(ev.p_fail)}${seen}`;
  if (level === 'stop') summary += ' · stop recommended: the test can be ended and the table freed';
  const axes = [];
  for (const [key, label] of [['inner', 'inner (x)'], ['outer', 'outer (y)']]) {
    const a = ev[key];
    if (!a || !Number.isFinite(a.predicted)) continue;
    axes.push([label, `std so far ${fmtNum(a.std_so_far, 3)}″ · predicted ${fmtNum(a.predicted, 3)}″ `
      + `[${fmtNum(a.pi_low, 3)}, ${fmtNum(a.pi_high, 3)}]″ (95 %) · limit ${fmtNum(a.limit, 3)}″ · P(fail) ${pct(a.p_fail)}`]);
  }
  return { level, badge, summary, axes };
}
