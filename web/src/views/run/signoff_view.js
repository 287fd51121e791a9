// The run's QA sign-off card: the current decision on the campaign's verdict (who, when, why)
// and a form to accept or reject it with a reason (POST api/v1/runs/ID/signoff, role qa or
// admin: the token field's key). A new sign-off supersedes the earlier ones, which stay
// (GET api/v1/runs/ID/signoffs); the run's pushed `run` events carry the current one.

import { api, isAbort } from '../../api.js';
import { h, clear, fmtTime } from '../../dom.js';

/** The sign-off line of a run answer's `signoff` (null: none yet). Pure, for tests. */
export function signoffText(so) {
  if (!so) return 'No QA sign-off yet.';
  const what = so.decision === 'accept' ? 'Accepted' : 'Rejected';
  return `${what} by ${so.actor} (${so.role}) on ${fmtTime(so.at)} UTC — verdict ${so.verdict}, fit #${so.fit_id}: ${so.reason}`;
}

export function createSignoffView({ container, id, signal, onError }) {
  const current = h('p', { class: 'signoff-current', 'data-signoff': 'none' }, 'Loading…');
  const decision = h('select', { name: 'decision' },
    h('option', { value: 'accept' }, 'Accept'), h('option', { value: 'reject' }, 'Reject'));
  const reason = h('textarea', { name: 'reason', rows: 2, maxlength: 4096, placeholder: 'Reason (required)' });
  const status = h('span', { class: 'muted small' });
  const submit = h('button', { type: 'submit' }, 'Sign off');
  const form = h('form', { class: 'signoff-form', onsubmit: (e) => { e.preventDefault(); send(); } },
    h('label', {}, 'Decision ', decision), reason, submit, status);
  clear(container).append(
    h('h2', {}, 'QA sign-off'),
    current,
    h('p', { class: 'muted small' }, 'Accept or reject the current campaign verdict with a reason (role qa or admin; the key goes in the token field). Each sign-off is kept; the newest counts.'),
    form);

  function draw(run) {
    const so = run ? run.signoff : null;
    current.textContent = signoffText(so);
    current.dataset.signoff = so ? so.decision : 'none';
  }

  async function send() {
    const text = reason.value.trim();
    if (!text) {
      status.textContent = 'A reason is required.';
      return;
    }
    submit.disabled = true;
    status.textContent = 'Saving…';
    try {
      const so = await api(`api/v1/runs/${id}/signoff`, { method: 'POST', body: { decision: decision.value, reason: text }, signal });
      draw({ signoff: so });
      reason.value = '';
      status.textContent = 'Saved.';
    } catch (err) {
      if (isAbort(err)) return;
      status.textContent = err.status === 401 || err.status === 403 ? `Not allowed: ${err.message}` : '';
      if (err.status !== 401 && err.status !== 403) onError(err);
    } finally {
      submit.disabled = false;
    }
  }

  return { draw };
}
