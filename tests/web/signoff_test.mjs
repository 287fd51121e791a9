// The run page's QA sign-off line (web/src/views/run/signoff_view.js signoffText).
import test from 'node:test';
import assert from 'node:assert/strict';
import { signoffText } from '../../web/src/views/run/signoff_view.js';

test('no sign-off yet', () => {
  assert.equal(signoffText(null), 'No QA sign-off yet.');
});

test('a sign-off names who, when, the verdict, the fit and why', () => {
  const text = signoffText({
    decision: 'reject', actor: 'quinn', role: 'qa', at: 1800000000, verdict: 'marginal', fit_id: 12,
    reason: 'outer axis at the limit',
  });
  assert.equal(text, 'Rejected by quinn (qa) on 2027-01-15 08:00:00 UTC — verdict marginal, fit #12: outer axis at the limit');
  assert.match(signoffText({ decision: 'accept', actor: 'a', role: 'admin', at: 0, verdict: 'pass', fit_id: 1, reason: 'r' }), /^Accepted by a \(admin\)/);
});
