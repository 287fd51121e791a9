// DOM building and number/time formatting. Every value from the server goes into the page as
// text (h() never parses HTML), so a hostile serial or table name cannot inject markup.

/** h('div', {class: 'x', onclick: f, dataset: {a: 1}}, child, 'text', [more]) → Element. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === 'class') el.className = v;
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (k === 'style' && typeof v === 'object') Object.assign(el.style, v);
    else if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, '');
    else el.setAttribute(k, String(v));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else if (c instanceof Node) el.appendChild(c);
    else el.appendChild(document.createTextNode(String(c)));
  }
}

export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

const finite = (v) => typeof v === 'number' && Number.isFinite(v);

// The zone times are shown in: the service's `timezone` (GET api/v1/config), UTC until it is
// known or when the browser does not know the zone.
let zone = 'UTC';
let zoneFormat = null;

/** Shows times in IANA zone `name` from now on; false (and UTC) when the browser cannot. */
export function setTimeZone(name) {
  if (!name || name === 'UTC') { zone = 'UTC'; zoneFormat = null; return true; }
  try {
    zoneFormat = new Intl.DateTimeFormat('en-CA', {
      timeZone: name, hourCycle: 'h23', year: 'numeric', month: '2-digit', day: '2-digit',
      hour: '2-digit', minute: '2-digit', second: '2-digit',
    });
    zone = name;
    return true;
  } catch {
    zone = 'UTC';
    zoneFormat = null;
    return false;
  }
}

/** The zone times are shown in ('UTC', 'Europe/Paris'), for column heads and labels. */
export function zoneName() {
  return zone;
}

// 'YYYY-MM-DD HH:MM:SS' of Unix seconds in the display zone.
function zoned(t) {
  if (!zoneFormat) {
    const s = new Date(t * 1000).toISOString();
    return `${s.slice(0, 10)} ${s.slice(11, 19)}`;
  }
  const p = Object.fromEntries(zoneFormat.formatToParts(new Date(t * 1000)).map((x) => [x.type, x.value]));
  return `${p.year}-${p.month}-${p.day} ${p.hour}:${p.minute}:${p.second}`;
}

/** Unix seconds → 'YYYY-MM-DD HH:MM:SS' in the display zone ('—' when absent). */
export function fmtTime(t, { seconds = true } = {}) {
  if (!finite(t)) return '—';
  return zoned(t).slice(0, seconds ? 19 : 16);
}

export function fmtDate(t) {
  return finite(t) ? zoned(t).slice(0, 10) : '—';
}

/** Duration in seconds → '3 d 4 h', '12 h 5 min', '40 s'. */
export function fmtDuration(s) {
  if (!finite(s)) return '—';
  const a = Math.abs(s);
  if (a >= 86400) return `${Math.floor(a / 86400)} d ${Math.round((a % 86400) / 3600)} h`;
  if (a >= 3600) return `${Math.floor(a / 3600)} h ${Math.round((a % 3600) / 60)} min`;
  if (a >= 60) return `${Math.floor(a / 60)} min ${Math.round(a % 60)} s`;
  return `${a.toFixed(a < 10 ? 1 : 0)} s`;
}

/** A number with `sig` significant digits; scientific outside 1e-3 … 1e6. */
export function fmtNum(v, sig = 4) {
  if (!finite(v)) return '—';
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e-3 && a < 1e6) {
    const decimals = Math.max(0, sig - 1 - Math.floor(Math.log10(a)));
    return v.toFixed(Math.min(decimals, 12));
  }
  return sciText(v, sig);
}

function sciText(v, sig) {
  const [m, e] = v.toExponential(sig - 1).split('e');
  return `${m}×10${superscript(Number(e))}`;
}

const SUP = { '-': '⁻', 0: '⁰', 1: '¹', 2: '²', 3: '³', 4: '⁴', 5: '⁵', 6: '⁶', 7: '⁷', 8: '⁸', 9: '⁹' };
function superscript(n) {
  return String(n).split('').map((c) => SUP[c] ?? c).join('');
}

/** Value ± standard error, the error to 2 significant digits and the value to the same decimal
 *  place: '2.0377 ± 0.0029', '(1.910 ± 0.059)×10⁻⁵'. Without a usable SE: fmtNum(v). */
export function fmtSe(v, se) {
  if (!finite(v)) return '—';
  if (!finite(se) || se <= 0) return fmtNum(v, 6);
  const last = Math.floor(Math.log10(se)) - 1; // decimal exponent of the last shown digit
  const top = Math.floor(Math.log10(Math.max(Math.abs(v), se)));
  if (top >= -3 && top < 6 && last >= -10) {
    const d = Math.max(0, -last);
    return `${v.toFixed(d)} ± ${se.toFixed(d)}`;
  }
  const d = Math.max(0, top - last);
  const scale = 10 ** top;
  return `(${(v / scale).toFixed(d)} ± ${(se / scale).toFixed(d)})×10${superscript(top)}`;
}

export function fmtPct(f) {
  return finite(f) ? `${(f * 100).toFixed(f >= 0.995 && f < 1 ? 1 : 0)} %` : '—';
}

const VERDICTS = new Set(['pass', 'marginal', 'fail']);

/** Verdict badge: pass / marginal / fail, or the fit status (pending, insufficient_data…). */
export function verdictBadge(verdict, { status } = {}) {
  const v = VERDICTS.has(verdict) ? verdict : null;
  const label = v || (status && status !== 'ok' ? status.replace(/_/g, ' ') : verdict || 'no verdict');
  return h('span', { class: `badge badge-${v || 'none'}`, 'data-verdict': v || 'none' }, label);
}

/** The early-verdict badge of a run in evaluation (views/run/prepare.js earlyVerdictInfo). */
export function earlyBadge(info) {
  return info ? h('span', { class: `badge badge-early-${info.level}`, 'data-early': info.level }, info.badge) : null;
}

export function stageBadge(stage) {
  return h('span', { class: `stage stage-${String(stage || 'unknown').replace(/[^a-z_]/gi, '')}` },
    String(stage || '—').replace(/_/g, ' '));
}

/** Progress bar for a run's schedule.progress ({fraction, data_time_h, plan_total_h}). */
export function progressBar(progress) {
  const f = progress && finite(progress.fraction) ? Math.max(0, Math.min(1, progress.fraction)) : null;
  const label = f === null ? '—'
    : `${(f * 100).toFixed(0)} %${progress && finite(progress.data_time_h) && finite(progress.plan_total_h)
      ? ` · ${progress.data_time_h.toFixed(1)} / ${progress.plan_total_h.toFixed(0)} h` : ''}`;
  return h('div', { class: 'progress', role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': 100,
    'aria-valuenow': f === null ? null : Math.round(f * 100), title: label },
  h('div', { class: 'progress-fill', style: { width: `${f === null ? 0 : f * 100}%` } }),
  h('span', { class: 'progress-label' }, label));
}

/** A two-column key/value table. rows: [[label, value|Node], …]; null rows are skipped. */
export function kvTable(rows, cls = 'kv') {
  return h('table', { class: cls }, h('tbody', {}, rows.filter(Boolean).map(([k, v]) =>
    h('tr', {}, h('th', { scope: 'row' }, k), h('td', {}, v)))));
}

/** A table with a header row. columns: labels; rows: arrays of cells (text or Node). */
export function dataTable(columns, rows, cls = 'data') {
  return h('table', { class: cls },
    h('thead', {}, h('tr', {}, columns.map((c) => h('th', { scope: 'col' }, c)))),
    h('tbody', {}, rows.map((r) => h('tr', {}, r.map((c) => h('td', {}, c))))));
}
