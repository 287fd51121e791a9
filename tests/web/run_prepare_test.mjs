// Unit test of the run view's data preparation (web/src/views/run/prepare.js): the live buffer
// (pushed samples appended in order, the decimated full range re-fetched with the pushed tail
// kept), zoom selection, phase and residual data, the holes refresh and list, the fit list,
// the Allan curves and the ωd / ωe conversion.
// Run: node --test tests/web/run_prepare_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import {
  SIDEREAL_RAD_S, fmtSpan, bufferOf, appendNewer, mergeRefetched, selectionRange, phaseData, liveInfoText,
  zoomInfoText, gapsDue, longestGaps, latestFitKey, sortedFits, targetFit, fitOptionLabel, fitPairTables,
  residualData, allanCurves, fftOmegaOverSidereal, streamAfter, nextWindowText,
} from '../../web/src/views/run/prepare.js';

const T0 = Date.UTC(2026, 0, 1) / 1000; // 2026-01-01 00:00:00 UTC
const samples = (ts) => ({ t: ts, theta_x: ts.map((t) => t / 10), theta_y: ts.map((t) => -t / 10) });

test('the buffer is a copy of the samples answer', () => {
  const d = samples([1, 2]);
  const buf = bufferOf(d);
  buf.t.push(3); buf.x.push(0.3); buf.y.push(-0.3);
  assert.deepEqual(d, samples([1, 2]), 'the answer is not changed');
});

test('pushed samples: only newer ones, in order', () => {
  const buf = bufferOf(samples([10, 20]));
  assert.equal(appendNewer(buf, samples([15, 20, 30, 25, 40])), 2, '15 and 20 are not newer, 25 is out of order');
  assert.deepEqual(buf, bufferOf(samples([10, 20, 30, 40])));
  assert.equal(appendNewer(buf, {}), 0, 'an event without arrays adds nothing');
  const empty = { t: [], x: [], y: [] };
  assert.equal(appendNewer(empty, samples([5, 5, 6])), 2, 'an empty buffer takes the first sample');
  assert.deepEqual(empty.t, [5, 6]);
});

test('re-fetch: the decimated full range, then the pushed samples after its last time', () => {
  // Pushed up to 130 while the fetch (decimated, last point 110) was under way.
  const buf = bufferOf(samples([90, 100, 110, 120, 130]));
  const merged = mergeRefetched(buf, samples([0, 50, 110]));
  assert.deepEqual(merged, bufferOf(samples([0, 50, 110, 120, 130])));
  assert.deepEqual(buf.t, [90, 100, 110, 120, 130], 'the old buffer is not changed');
  // Nothing pushed after the fetch: the fetch alone; an empty fetch keeps the whole buffer.
  assert.deepEqual(mergeRefetched(bufferOf(samples([1, 2])), samples([0, 5])).t, [0, 5]);
  assert.deepEqual(mergeRefetched(bufferOf(samples([1, 2])), samples([])).t, [1, 2]);
});

test('zoom selection: a drag wider than 4 px gives its x range, a click nothing', () => {
  const posToVal = (px) => T0 + px * 60; // a minute per pixel
  assert.deepEqual(selectionRange({ left: 10, width: 5 }, posToVal), { min: T0 + 600, max: T0 + 900 });
  assert.equal(selectionRange({ left: 10, width: 4 }, posToVal), null);
  assert.equal(selectionRange({ left: 10, width: 0 }, posToVal), null);
});

test('phase data: live buffer and the nominal curve when there is one', () => {
  const buf = bufferOf(samples([1, 2]));
  assert.deepEqual(phaseData(buf, null), [null, [[0.1, 0.2], [-0.1, -0.2]], [[], []]]);
  assert.deepEqual(phaseData(buf, { t: [1], theta_x: [3], theta_y: [4] })[2], [[3], [4]]);
});

test('live and zoom lines', () => {
  assert.equal(liveInfoText({ t: [] }), 'no samples yet');
  assert.equal(liveInfoText({ t: [T0, T0 + 12345] }), '2 points shown · last sample 2026-01-01 03:25:45 UTC');
  assert.equal(zoomInfoText(T0, T0 + 60, { t: new Array(1500), source_count: 12000, decimated: true }),
    'zoomed: 2026-01-01 00:00:00 – 2026-01-01 00:01:00 UTC, 1,500 of 12,000 samples (decimated); live view paused');
  assert.equal(zoomInfoText(T0, T0 + 60, { t: [1, 2], source_count: 2, decimated: false }),
    'zoomed: 2026-01-01 00:00:00 – 2026-01-01 00:01:00 UTC, 2 of 2 samples; live view paused');
});

test('holes refresh: forced, or more samples and the last fetch old enough', () => {
  const REFRESH_MS = 30000;
  const last = { samples: 100, fetchedAt: 1_000_000 };
  assert.equal(gapsDue({ samples: -1, fetchedAt: 0 }, 0, 1_000_000, REFRESH_MS), true, 'the first fetch');
  assert.equal(gapsDue(last, 100, 2_000_000, REFRESH_MS), false, 'same sample count');
  assert.equal(gapsDue(last, 200, 1_000_000 + REFRESH_MS - 1, REFRESH_MS), false, 'too soon');
  assert.equal(gapsDue(last, 200, 1_000_000 + REFRESH_MS, REFRESH_MS), true);
  assert.equal(gapsDue(last, 100, 1_000_000, REFRESH_MS, true), true, 'forced');
});

test('holes list: the longest first, at most the limit; a span under 10 s to 3 digits', () => {
  const answer = { gaps: [{ from: 1, missing_s: 5 }, { from: 2, missing_s: 50 }, { from: 3, missing_s: 0.15 }, { from: 4, missing_s: 20 }] };
  assert.deepEqual(longestGaps(answer, 2).map((g) => g.from), [2, 4]);
  assert.deepEqual(longestGaps(answer, 20).map((g) => g.missing_s), [50, 20, 5, 0.15]);
  assert.equal(answer.gaps[0].from, 1, 'the answer is not reordered');
  assert.deepEqual(longestGaps(null, 20), []);
  assert.equal(fmtSpan(0.15), '0.150 s');
  assert.equal(fmtSpan(2), '2.00 s');
  assert.equal(fmtSpan(90), '1 min 30 s');
  assert.equal(fmtSpan(NaN), '—');
});

test('fits: newest first, the chosen one while listed, else the run\'s latest', () => {
  const fits = sortedFits({ fits: [{ id: 3 }, { id: 7 }, { id: 5 }] });
  assert.deepEqual(fits.map((f) => f.id), [7, 5, 3]);
  assert.deepEqual(sortedFits({}), []);
  const run = { latest_fit: { id: 5 } };
  assert.equal(targetFit(fits, run, null), 5);
  assert.equal(targetFit(fits, run, 3), 3);
  assert.equal(targetFit(fits, run, 4), 5, 'a chosen fit no longer listed');
  assert.equal(targetFit(fits, { latest_fit: null }, null), 7, 'without a latest fit: the newest');
  assert.equal(latestFitKey({ latest_fit: { id: 5, created_at: 99, stale: false } }), '5:99:false');
  assert.notEqual(latestFitKey({ latest_fit: { id: 5, created_at: 99, stale: true } }), '5:99:false', 'restaled');
  assert.equal(latestFitKey({ latest_fit: null }), null);
  assert.equal(fitOptionLabel({ id: 7, window_key: 'd2-3', trigger: 'schedule', status: 'ok', verdict: 'pass', warnings: 2, stale: true, current: false }),
    '#7 · d2-3 · schedule · ok · pass · 2 warnings · stale · superseded');
  assert.equal(fitOptionLabel({ id: 8, trigger: 'manual', status: 'failed', warnings: 1 }), '#8 ·  · manual · failed · 1 warning');
});

test('fit series: the tables of one axis and the residuals, outer first', () => {
  const raw = { t: [1, 2], theta_x: [0.1, 0.2], theta_y: [0.3, 0.4] };
  const nom = { t: [1.5], theta_x: [0.15], theta_y: [0.35] };
  assert.deepEqual(fitPairTables(raw, nom, 'theta_y'), [[[1, 2], [0.3, 0.4]], [[1.5], [0.35]]]);
  assert.deepEqual(fitPairTables(raw, null, 'theta_x'), [[[1, 2], [0.1, 0.2]], null], 'no nominal curve (older server)');
  assert.deepEqual(residualData({ t: [1], outer_arcsec: [2.5], inner_arcsec: [-1] }), [[1], [2.5], [-1]]);
  assert.deepEqual(residualData(null), [[], [], []]);
});

test('Allan curves: deviations with bands, then the residual ones dashed, each when present', () => {
  const colors = { inner: 'I', outer: 'O', residualInner: 'RI', residualOuter: 'RO' };
  const p = [{ tau_s: 1, adev_deg_per_h: 1 }];
  const curves = allanCurves({ outer: { points: p, confidence: 0.9 }, inner: {}, residual_outer: { points: p } }, colors);
  assert.deepEqual(curves, [
    { label: 'inner', color: 'I', points: [], band: true, confidence: undefined },
    { label: 'outer', color: 'O', points: p, band: true, confidence: 0.9 },
    { label: 'residual outer', color: 'RO', points: p, dash: [4, 3] },
  ]);
  assert.deepEqual(allanCurves(undefined, colors), []);
});

test('ωd / ωe: the FFT estimate in units of the Earth rate', () => {
  assert.equal(SIDEREAL_RAD_S, 7.2921150e-5);
  assert.equal(fftOmegaOverSidereal({ fft_omega_d_rad_s: 2 * SIDEREAL_RAD_S }), 2);
  assert.ok(Math.abs(fftOmegaOverSidereal({ fft_omega_d_rad_s: 7.2921150e-5 * 1.0027 }) - 1.0027) < 1e-12);
  assert.equal(fftOmegaOverSidereal({ fft_omega_d_rad_s: null }), null);
  assert.equal(fftOmegaOverSidereal({}), null);
  assert.equal(fftOmegaOverSidereal(undefined), null);
});

test('the stream resumes after the last sample shown, else the run\'s', () => {
  assert.equal(streamAfter({ t: [5, 9] }, { last_t: 20 }), 9);
  assert.equal(streamAfter({ t: [] }, { last_t: 20 }), 20);
  assert.equal(streamAfter({ t: [] }, null), '');
  assert.equal(streamAfter({ t: [] }, { last_t: null }), '');
});

test('next window: key, completion and ETA', () => {
  assert.equal(nextWindowText({ key: 'eval', completes_at_data_h: 72, eta_wall_s: 5400 }), 'eval · complete at 72.0 h of data · in 1 h 30 min at the current rate');
  assert.equal(nextWindowText({}), '—');
});

test('the stream badge: live only while data arrive, stalled since HH:MM, none when finished', async () => {
  const { streamBadge, liveLabel } = await import('../../web/src/views/run/prepare.js');
  const since = Date.UTC(2026, 0, 1, 4, 12, 30) / 1000;
  assert.deepEqual(streamBadge({ state: 'live', last_sample_age_s: 0.4 }, since), { state: 'live', text: '● live' });
  assert.equal(streamBadge({ state: 'finished', last_sample_age_s: 3 }, since), null, 'a finished run has no badge');
  assert.equal(streamBadge(undefined, since), null);
  assert.deepEqual(streamBadge({ state: 'idle' }, since), { state: 'idle', text: 'waiting for data' });
  const stalled = { state: 'stalled', stalled_since_s: since, last_sample_wall_s: since, last_sample_age_s: 40 };
  assert.deepEqual(streamBadge(stalled, since + 185), { state: 'stalled', text: 'stalled since 04:12 UTC (3 min 5 s)' },
    'the age advances with the clock');
  assert.equal(streamBadge(stalled, since + 10).text, 'stalled since 04:12 UTC (40 s)', 'never younger than the server said');
  // The run page's label: the connection's text until it is open, then the run's stream.
  assert.deepEqual(liveLabel('connecting', 'connecting…', stalled, since + 60), { state: 'connecting', text: 'connecting…' });
  assert.equal(liveLabel('open', '● live', stalled, since + 60).text, 'stalled since 04:12 UTC (1 min 0 s)');
  assert.equal(liveLabel('open', '● live', { state: 'live' }, since).text, '● live');
  assert.deepEqual(liveLabel('open', '● live', { state: 'finished' }, since), { state: 'finished', text: '' });
  assert.deepEqual(liveLabel('retrying', 'reconnecting…', { state: 'finished' }, since), { state: 'finished', text: '' });
  assert.equal(liveLabel('open', '● live', undefined, since).text, '● live', 'a server without stream');
});

test('the next window of a stalled run has no ETA but says since when', () => {
  const nw = { key: 'campaign', completes_at_data_h: 72, eta_wall_s: null, stalled_since: '2026-01-01T04:12:30Z' };
  assert.equal(nextWindowText(nw), 'campaign · complete at 72.0 h of data · no ETA: stalled since 04:12 UTC');
  assert.equal(nextWindowText({ ...nw, eta_wall_s: 420, stalled_since: null }), 'campaign · complete at 72.0 h of data · in 7 min 0 s at the current rate');
});
