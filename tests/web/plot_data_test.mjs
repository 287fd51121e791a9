// Unit test of the plots' pure parts (web/src/plot_data.js): point counts, the sparse-points
// time range, tick labels, the phase portrait's equal ranges and the Allan plot's columns.
// Run: node --test tests/web/plot_data_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import { countPoints, paddedTimeRange, utcTicks, numTicks, equalRange, allanColumns } from '../../web/src/plot_data.js';

const DAY_S = 86400;

test('point counts: aligned data skips null and undefined, mode 2 counts each xs', () => {
  assert.deepEqual(countPoints([[1, 2, 3, 4], [1, null, 3, undefined], [null, null, null, null]], 1), [2, 0]);
  assert.deepEqual(countPoints([[1, 2], [0, 0]], 1), [2], 'zero is a point');
  assert.deepEqual(countPoints([[], null], 1), [0], 'a missing series has none');
  assert.deepEqual(countPoints([null, [[1, 2, 3], [4, 5, 6]], [[], []], null], 2), [3, 0, 0]);
});

test('sparse time range: 5 % padding, ±1 day around one point, a day without points', () => {
  assert.deepEqual(paddedTimeRange({ data: [[1000, 2000, 3000]] }), [900, 3100]);
  assert.deepEqual(paddedTimeRange({ data: [[null, 5000, NaN]] }), [5000 - DAY_S, 5000 + DAY_S], 'non-finite times are ignored');
  assert.deepEqual(paddedTimeRange({ data: [[]] }), [0, DAY_S]);
  assert.deepEqual(paddedTimeRange({ data: [] }), [0, DAY_S]);
});

test('UTC ticks: the date under the first tick of each day, dates or months for long steps', () => {
  const t0 = Date.UTC(2026, 0, 1, 22, 0, 0) / 1000; // 2026-01-01 22:00 UTC
  assert.deepEqual(utcTicks(null, [t0, t0 + 3600, t0 + 7200, t0 + 10800], 0, 60, 3600),
    ['22:00\n01-01', '23:00', '00:00\n01-02', '01:00']);
  assert.deepEqual(utcTicks(null, [t0, t0 + 30], 0, 60, 30), ['22:00:00\n01-01', '22:00:30'], 'seconds below a minute');
  assert.deepEqual(utcTicks(null, [t0, t0 + DAY_S, null], 0, 60, DAY_S), ['01-01', '01-02', '']);
  assert.deepEqual(utcTicks(null, [t0, t0 + 31 * DAY_S], 0, 60, 31 * DAY_S), ['2026-01', '2026-02']);
});

test('value ticks: decimals from the step, scientific for tiny and huge magnitudes', () => {
  assert.deepEqual(numTicks(null, [0, 0.5, 1], 1, 50, 0.5), ['0.0', '0.5', '1.0']);
  assert.deepEqual(numTicks(null, [10, 20, 30], 1, 50, 10), ['10', '20', '30']);
  assert.deepEqual(numTicks(null, [0.001, 0.002, null], 1, 50, 0.001), ['0.001', '0.002', '']);
  // Drift coefficients ~1e-5 /h: one more digit than the step's decade needs.
  assert.deepEqual(numTicks(null, [0, 1e-5, 2e-5], 1, 50, 1e-5), ['0', '1e-5', '2e-5']);
  assert.deepEqual(numTicks(null, [1.5e-5, 2.5e-5], 1, 50, 1e-6), ['1.5e-5', '2.5e-5']);
  assert.deepEqual(numTicks(null, [2e6, 4e6], 1, 50, 2e6), ['2e+6', '4e+6']);
});

test('phase portrait ranges: equal spans centred on the finite points, 8 % wider', () => {
  // x spans 2 (−1…1), y spans 1 (4…5): both axes get 2 × 1.08 around their centres.
  const r = equalRange([null, [[-1, 0, 1], [4, 5, 4.5]], [[0, null, NaN], [4.5, 3, 100]]]);
  const close = (a, b) => assert.ok(Math.abs(a - b) < 1e-12, `${a} ≈ ${b}`);
  close(r.x[0], -1.08); close(r.x[1], 1.08);
  close(r.y[0], 4.5 - 1.08); close(r.y[1], 4.5 + 1.08);
  close(r.x[1] - r.x[0], r.y[1] - r.y[0]);
  // A single point: the smallest span, 1e-6 × 1.08.
  const one = equalRange([null, [[2], [3]]]);
  close(one.x[1] - one.x[0], 1.08e-6);
  close((one.y[0] + one.y[1]) / 2, 3);
  assert.deepEqual(equalRange([null, [[], []], [[null], [1]]]), { x: [-1, 1], y: [-1, 1] }, 'no finite point');
});

test('Allan columns: the union of taus, sorted; nulls where a log axis cannot go', () => {
  const { taus, columns } = allanColumns([
    { points: [{ tau_s: 10, adev_deg_per_h: 1e-3, ci_low: 8e-4, ci_high: 1.2e-3 }, { tau_s: 1, adev_deg_per_h: 2e-3, ci_low: 0, ci_high: 3e-3 }] },
    { points: [{ tau_s: 100, adev_deg_per_h: -1, ci_low: NaN, ci_high: 5 }, { tau_s: 0, adev_deg_per_h: 1 }, { tau_s: 10, adev_deg_per_h: 4e-4 }] },
  ]);
  assert.deepEqual(taus, [1, 10, 100], 'τ = 0 is dropped (log axis)');
  assert.deepEqual(columns[0], { adev: [2e-3, 1e-3, null], lo: [null, 8e-4, null], hi: [3e-3, 1.2e-3, null] });
  assert.deepEqual(columns[1], { adev: [null, 4e-4, null], lo: [null, null, null], hi: [null, null, 5] });
  assert.deepEqual(allanColumns([]), { taus: [], columns: [] });
});
