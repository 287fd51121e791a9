// The run's lifecycle card: Finish / Abort (an active run) and Archive / Delete / Restore (an
// ended one), each after a confirm step; the metadata, shown and edited (PATCH); the notes,
// listed with an add form. The actions need the admin token (api.js keeps the token the user
// entered); without it the server's 401 is shown in the card.

import { ApiError, isAbort } from '../../api.js';
import { h, clear, fmtTime, zoneName } from '../../dom.js';
import { parseUtc } from '../../notes.js';

const ACTIONS = {
  finish: { label: 'Finish', confirm: 'Finish', reason: true, call: (d, reason) => d.finish({ status: 'finished', ...(reason ? { reason } : {}) }) },
  abort: { label: 'Abort', confirm: 'Abort', reason: true, call: (d, reason) => d.finish({ status: 'aborted', ...(reason ? { reason } : {}) }) },
  archive: { label: 'Archive', confirm: 'Archive', call: (d) => d.archive() },
  delete: { label: 'Delete', confirm: 'Delete', call: (d) => d.remove() },
  restore: { label: 'Restore', confirm: 'Restore', call: (d) => d.restore() },
};

/** The actions offered for run r (the run JSON). */
export function runActions(r) {
  const life = r.lifecycle || {};
  if (r.status === 'active') return ['finish', 'abort'];
  const out = [];
  if (!life.archived_at && !life.deleted_at) out.push('archive');
  if (!life.deleted_at) out.push('delete');
  if (life.archived_at || life.deleted_at) out.push('restore');
  return out;
}

function errorText(err) {
  if (err instanceof ApiError && err.status === 401) return 'This needs the admin token (set it with “Token” at the top).';
  return err && err.message ? err.message : String(err);
}

/** The card in el.lifecycle. data: runData(); onChanged(): an action or edit committed (reload
 *  the run); onNotes(notes): the notes were (re)loaded; onError(err): a failed load. */
export function createLifecycleView({ el, data, onChanged, onNotes, onError }) {
  const box = {
    state: h('p', { class: 'muted small', id: 'run-lifecycle-state' }),
    actions: h('div', { class: 'run-actions', id: 'run-actions' }),
    confirm: h('div', { class: 'run-confirm', id: 'run-confirm', hidden: true }),
    message: h('p', { class: 'action-msg', id: 'run-action-msg', role: 'status' }),
    metadata: h('div', { id: 'run-metadata' }),
    notes: h('div', { id: 'notes-list' }),
    form: h('form', { id: 'note-form', class: 'note-form' }),
  };
  let run = null;
  let shownKey = '';
  let busy = false;
  let editing = false;
  let confirming = null;

  clear(el.lifecycle).append(
    h('div', { class: 'card-head' }, h('h2', {}, 'Campaign'), box.actions),
    box.state, box.confirm, box.message,
    h('div', { class: 'grid-2' },
      h('div', {}, h('h3', {}, 'Metadata'), box.metadata),
      h('div', {}, h('h3', {}, 'Notes'), box.notes, box.form)),
  );

  function say(text, cls = '') {
    box.message.textContent = text;
    box.message.className = `action-msg ${cls}`;
  }

  async function act(name, reason) {
    if (busy) return;
    busy = true;
    try {
      await ACTIONS[name].call(data, reason);
      say(`${ACTIONS[name].label}: done.`, 'ok');
      confirming = null;
      box.confirm.hidden = true;
      await onChanged();
    } catch (err) {
      if (!isAbort(err)) say(`${ACTIONS[name].label} failed: ${errorText(err)}`, 'error');
    } finally {
      busy = false;
    }
  }

  function askConfirm(name) {
    confirming = name;
    const a = ACTIONS[name];
    const reason = a.reason ? h('input', { id: 'run-confirm-reason', type: 'text', maxlength: 500, placeholder: 'reason (optional)', size: 40 }) : null;
    clear(box.confirm).append(
      h('span', {}, `${a.confirm} run #${run.id}?${name === 'delete' ? ' It is hidden at once; its data are purged after the retention period unless restored.' : ''} `),
      reason,
      h('button', { type: 'button', id: 'run-confirm-yes', class: 'danger', onclick: () => act(name, reason ? reason.value.trim() : '') }, `Yes, ${a.confirm.toLowerCase()}`),
      h('button', { type: 'button', id: 'run-confirm-no', onclick: () => { confirming = null; box.confirm.hidden = true; } }, 'Cancel'),
    );
    box.confirm.hidden = false;
    if (reason) reason.focus();
  }

  function drawState(r) {
    const life = r.lifecycle || {};
    const parts = [`status ${r.status}`];
    if (r.finished_at) parts.push(`ended ${fmtTime(r.finished_at)} ${zoneName()}${life.finished_by ? ` by ${life.finished_by}` : ''}${life.finish_reason ? ` (${life.finish_reason.replace(/_/g, ' ')})` : ''}`);
    if (life.archived_at) parts.push(`archived ${fmtTime(life.archived_at)} ${zoneName()}`);
    if (life.deleted_at) parts.push(`deleted ${fmtTime(life.deleted_at)} ${zoneName()}, purged after ${fmtTime(life.purge_after)} ${zoneName()}`);
    box.state.textContent = parts.join(' · ');
    clear(box.actions).append(...runActions(r).map((name) => h('button', {
      type: 'button', id: `run-${name}`, class: name === 'abort' || name === 'delete' ? 'danger' : '', onclick: () => askConfirm(name),
    }, ACTIONS[name].label)));
  }

  function drawMetadata(r) {
    const text = JSON.stringify(r.metadata || {}, null, 2);
    clear(box.metadata).append(
      Object.keys(r.metadata || {}).length ? h('pre', { class: 'metadata', id: 'metadata-view' }, text) : h('p', { class: 'muted', id: 'metadata-view' }, 'none'),
      h('button', { type: 'button', id: 'metadata-edit', onclick: () => editMetadata(text) }, 'Edit'),
    );
  }

  function editMetadata(text) {
    editing = true;
    const area = h('textarea', { id: 'metadata-text', rows: 8, cols: 50, spellcheck: 'false' });
    area.value = text;
    const err = h('p', { class: 'action-msg error', id: 'metadata-error' });
    const save = async () => {
      let value;
      try {
        value = JSON.parse(area.value);
      } catch (e) {
        err.textContent = `Not JSON: ${e.message}`;
        return;
      }
      if (!value || typeof value !== 'object' || Array.isArray(value)) {
        err.textContent = 'The metadata must be a JSON object.';
        return;
      }
      try {
        await data.patch({ metadata: value });
        editing = false;
        say('Metadata saved.', 'ok');
        await onChanged();
        if (run) drawMetadata(run);
      } catch (e) {
        if (!isAbort(e)) err.textContent = errorText(e);
      }
    };
    clear(box.metadata).append(area, err,
      h('button', { type: 'button', id: 'metadata-save', onclick: save }, 'Save'),
      h('button', { type: 'button', onclick: () => { editing = false; if (run) drawMetadata(run); } }, 'Cancel'));
  }

  function drawNotes(notes) {
    clear(box.notes);
    if (!notes.length) {
      box.notes.append(h('p', { class: 'muted' }, 'No notes yet.'));
      return;
    }
    box.notes.append(h('ul', { class: 'notes' }, notes.map((n) => h('li', { class: 'note', dataset: { id: n.id } },
      h('span', { class: 'note-time' }, `${fmtTime(n.t_from_s)}${Number.isFinite(n.t_to_s) ? ` – ${fmtTime(n.t_to_s)}` : ''} ${zoneName()}`), ' ',
      h('span', { class: 'note-text' }, n.text), ' ',
      h('span', { class: 'muted small' }, `— ${n.author}`), ' ',
      h('button', { type: 'button', class: 'note-delete small', title: 'Delete this note', onclick: () => removeNote(n.id) }, '×')))));
  }

  async function loadNotes() {
    try {
      const answer = await data.notes();
      const notes = answer.notes || [];
      drawNotes(notes);
      onNotes(notes);
    } catch (err) {
      if (!isAbort(err)) onError(err);
    }
  }

  async function removeNote(nid) {
    try {
      await data.deleteNote(nid);
      say('Note deleted.', 'ok');
      await loadNotes();
    } catch (err) {
      if (!isAbort(err)) say(`Delete failed: ${errorText(err)}`, 'error');
    }
  }

  const from = h('input', { id: 'note-from', type: 'text', size: 20, placeholder: 'YYYY-MM-DD HH:MM:SS' });
  const to = h('input', { id: 'note-to', type: 'text', size: 20, placeholder: 'optional end' });
  const text = h('textarea', { id: 'note-text', rows: 2, cols: 40, maxlength: 2000, placeholder: 'e.g. table bumped at 14:02' });
  const formError = h('p', { class: 'action-msg error', id: 'note-error' });
  box.form.append(
    h('label', {}, 'From (UTC) ', from), ' ', h('label', {}, 'to ', to), h('br'), text, h('br'),
    h('button', { type: 'submit', id: 'note-add' }, 'Add note'), formError);
  box.form.addEventListener('submit', async (e) => {
    e.preventDefault();
    formError.textContent = '';
    const t0 = parseUtc(from.value);
    const t1 = to.value.trim() ? parseUtc(to.value) : null;
    if (t0 === null) { formError.textContent = 'From: expected a UTC time YYYY-MM-DD HH:MM[:SS].'; return; }
    if (to.value.trim() && t1 === null) { formError.textContent = 'To: expected a UTC time or nothing.'; return; }
    if (!text.value.trim()) { formError.textContent = 'The note needs a text.'; return; }
    try {
      await data.addNote({ t_from_s: t0, ...(t1 !== null ? { t_to_s: t1 } : {}), text: text.value.trim() });
      text.value = '';
      to.value = '';
      say('Note added.', 'ok');
      await loadNotes();
    } catch (err) {
      if (!isAbort(err)) formError.textContent = errorText(err);
    }
  });

  return {
    /** Draws run r (a run answer); parts the user is editing are left alone. */
    draw(r) {
      run = r;
      if (!from.value && Number.isFinite(r.last_t)) from.value = fmtTime(r.last_t);
      const key = JSON.stringify([r.status, r.finished_at, r.lifecycle, r.metadata]);
      if (key === shownKey) return;
      shownKey = key;
      drawState(r);
      if (confirming && !runActions(r).includes(confirming)) { confirming = null; box.confirm.hidden = true; }
      if (!editing) drawMetadata(r);
    },
    loadNotes,
  };
}
