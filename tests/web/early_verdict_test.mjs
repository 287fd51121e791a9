// Unit test of the early-verdict text of the run page and the runs list
// (web/src/views/run/prepare.js earlyVerdictInfo; schedule.early_verdict of GET /api/v1/runs/{id}).
// Run: node --test tests/web/early_verdict_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import { earlyVerdictInfo } from '../../web/src/views/run/prepare.js';

const axis = (p, predicted) => ({
  std_so_far: 8.1, predicted, pi_low: predicted - 0.5, pi_high: predicted + 1, p_fail: p, limit: 8.64,
  samples: 3600, expected_samples: 86400,
});
const verdict = (p, { at_risk = p >= 0.5, stop = p >= 0.99 } = {}) => ({
  status: 'ok', inner: axis(p, 9.2), outer: axis(0, 3.1), p_fail: p, at_risk, stop_recommended: stop,
  evaluated_fraction: 0.25, at: 1767400000,
});

test('no verdict, pending or unavailable: nothing to show', () => {
  assert.equal(earlyVerdictInfo(null), null);
  assert.equal(earlyVerdictInfo({ status: 'pending' }), null);
  assert.equal(earlyVerdictInfo({ status: 'unavailable', error: { code: 'window_too_short' } }), null);
});

test('at risk: P(fail) in percent with the predicted interval per axis', () => {
  const info = earlyVerdictInfo(verdict(0.97));
  assert.equal(info.level, 'at_risk');
  assert.equal(info.badge, 'at risk');
  assert.match(info.summary, /^at risk: P\(fail\) 97 %/);
  assert.match(info.summary, /25 % of the evaluation window seen/);
  assert.equal(info.axes.length, 2);
  assert.match(info.axes[0][1], /predicted 9\.20″ \[8\.70, 10\.2\]″ \(95 %\)/);
  assert.match(info.axes[0][1], /limit 8\.64″/);
  assert.doesNotMatch(info.summary, /stop recommended/);
});

test('stop recommended says so; on track is neither', () => {
  const stop = earlyVerdictInfo(verdict(0.995));
  assert.equal(stop.level, 'stop');
  assert.equal(stop.badge, 'stop recommended');
  assert.match(stop.summary, /P\(fail\) 99\.5 %/);
  assert.match(stop.summary, /stop recommended/);
  // Above the threshold but before the minimum share: at risk only (the server decides).
  assert.equal(earlyVerdictInfo(verdict(0.999, { stop: false })).level, 'at_risk');
  const ok = earlyVerdictInfo(verdict(0.02));
  assert.equal(ok.level, 'ok');
  assert.match(ok.summary, /^P\(fail\) 2 %/);
});
