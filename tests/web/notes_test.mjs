// Unit test of the run view's note helpers (web/src/notes.js): the marks drawn on the time
// plots (instants as lines, ranges as bands, clipped to the visible range), the notes under
// the cursor, the UTC time of the add form, and the lifecycle actions offered for a run.
// Run: node --test tests/web/notes_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import { noteMarks, notesAt, parseUtc, notesTitle } from '../../web/src/notes.js';

const notes = [
  { id: 1, t_from_s: 100, t_to_s: null, text: 'bumped', author: 'admin' },
  { id: 2, t_from_s: 150, t_to_s: 300, text: 'door open', author: 'kim' },
  { id: 3, t_from_s: 900, t_to_s: null, text: 'outside', author: 'admin' },
];
const toPx = (t) => t; // one pixel per second

test('marks: an instant is a thin line, a range a band, clipped to [min, max]', () => {
  const m = noteMarks(notes, 0, 200, toPx, 2);
  assert.equal(m.length, 2);
  assert.deepEqual(m[0], { note: notes[0], x0: 99, w: 2 });
  assert.deepEqual(m[1], { note: notes[1], x0: 150, w: 50 }); // clipped at max = 200
  assert.deepEqual(noteMarks(notes, 301, 899, toPx), []);
  assert.deepEqual(noteMarks(null, 0, 1, toPx), []);
  assert.deepEqual(noteMarks([{ t_from_s: NaN }], 0, 1, toPx), []);
});

test('hover: the notes within the tolerance of the cursor', () => {
  const m = noteMarks(notes, 0, 1000, toPx, 2);
  assert.deepEqual(notesAt(m, 103).map((n) => n.id), [1]);
  assert.deepEqual(notesAt(m, 120).map((n) => n.id), []);
  assert.deepEqual(notesAt(m, 250).map((n) => n.id), [2]);
  assert.equal(notesTitle(notesAt(m, 250)), 'door open (kim)');
});

test('parseUtc: UTC times of the add form', () => {
  assert.equal(parseUtc('2026-12-22 14:02:00'), Date.UTC(2026, 11, 22, 14, 2, 0) / 1000);
  assert.equal(parseUtc('2026-12-22T14:02Z'), Date.UTC(2026, 11, 22, 14, 2, 0) / 1000);
  assert.equal(parseUtc(' 2026-12-22 14:02:30.5 '), Date.UTC(2026, 11, 22, 14, 2, 30) / 1000 + 0.5);
  assert.equal(parseUtc('2026-02-31 00:00'), null);
  assert.equal(parseUtc('2026-12-22 24:00'), null);
  assert.equal(parseUtc('yesterday'), null);
  assert.equal(parseUtc(''), null);
});

test('lifecycle actions offered by the run card', async () => {
  const { runActions } = await import('../../web/src/views/run/lifecycle_view.js');
  assert.deepEqual(runActions({ status: 'active', lifecycle: {} }), ['finish', 'abort']);
  assert.deepEqual(runActions({ status: 'finished', lifecycle: {} }), ['archive', 'delete']);
  assert.deepEqual(runActions({ status: 'aborted', lifecycle: { archived_at: 1 } }), ['delete', 'restore']);
  assert.deepEqual(runActions({ status: 'finished', lifecycle: { deleted_at: 1 } }), ['restore']);
});
