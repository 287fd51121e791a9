// Notes of a run (GET api/v1/runs/ID/notes) on the time plots: pure helpers for the marks
// drawn (a vertical line for an instant, a band for a range), the note under the cursor, and
// the UTC time the add form takes.

/** The marks of `notes` ([{t_from_s, t_to_s}]) visible in [min, max], in pixels through
 *  toPx(t): [{note, x0, w}] with w ≥ minWidth (an instant is a minWidth-wide line). */
export function noteMarks(notes, min, max, toPx, minWidth = 2) {
  const out = [];
  for (const note of notes || []) {
    const from = note.t_from_s;
    const to = Number.isFinite(note.t_to_s) ? note.t_to_s : from;
    if (!Number.isFinite(from) || to < min || from > max) continue;
    const a = toPx(Math.max(from, min));
    const b = toPx(Math.min(to, max));
    const w = Math.max(minWidth, b - a);
    out.push({ note, x0: w === minWidth ? a - minWidth / 2 : a, w });
  }
  return out;
}

/** The notes whose mark is within `tolPx` pixels of pixel x (marks from noteMarks). */
export function notesAt(marks, x, tolPx = 4) {
  return marks.filter((m) => x >= m.x0 - tolPx && x <= m.x0 + m.w + tolPx).map((m) => m.note);
}

/** 'YYYY-MM-DD HH:MM[:SS]' (UTC; a 'T' separator and a trailing 'Z' are accepted) → Unix s, or
 *  null for anything else. '' → null. */
export function parseUtc(text) {
  const m = /^\s*(\d{4})-(\d{2})-(\d{2})[ T](\d{2}):(\d{2})(?::(\d{2}(?:\.\d+)?))?Z?\s*$/.exec(text || '');
  if (!m) return null;
  const [, y, mo, d, hh, mm, ss] = m;
  const ms = Date.UTC(Number(y), Number(mo) - 1, Number(d), Number(hh), Number(mm), 0);
  const t = ms / 1000 + (ss ? Number(ss) : 0);
  const back = new Date(ms);
  // Reject rolled-over dates (2026-02-31) and out-of-range fields.
  if (back.getUTCMonth() !== Number(mo) - 1 || back.getUTCDate() !== Number(d)) return null;
  if (Number(hh) > 23 || Number(mm) > 59 || (ss && Number(ss) >= 60)) return null;
  return t;
}

/** The hover text of notes: one line each, "text (author)". */
export function notesTitle(notes) {
  return notes.map((n) => `${n.text} (${n.author})`).join('\n');
}
