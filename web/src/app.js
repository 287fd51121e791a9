// servodrift dashboard: hash routing (#/runs, #/runs/12, #/gyros/SERIAL, #/models/MODEL,
// #/reports, #/compare?runs=12,13), so the
// server only serves static files; each view returns a cleanup function that stops its
// requests, streams, timers and plots when the route changes.

import { api, getToken, setToken, ApiError } from './api.js';
import { h, clear, setTimeZone } from './dom.js';
import { dbg } from './state.js';
import { renderRuns } from './views/runs.js';
import { renderRun } from './views/run.js';
import { renderGyro } from './views/gyro.js';
import { renderModel } from './views/model.js';
import { renderReports } from './views/reports.js';
import { renderCompare } from './views/compare.js';

const view = document.getElementById('view');
const banner = document.getElementById('banner');
let cleanup = null;

const ctx = {
  error(err) {
    const msg = err instanceof ApiError
      ? (err.status === 401 || err.status === 403
        ? `${err.message} — this server needs a token: enter it at the top right.`
        : `${err.status ? `HTTP ${err.status}: ` : ''}${err.message}`)
      : String(err && err.message ? err.message : err);
    dbg.errors.push(msg);
    if (dbg.errors.length > 50) dbg.errors.shift();
    banner.textContent = msg;
    banner.hidden = false;
  },
  clearError() {
    banner.hidden = true;
    banner.textContent = '';
  },
};

function parseRoute() {
  const raw = window.location.hash.replace(/^#\/?/, '');
  const [path, qs = ''] = raw.split('?');
  const parts = path.split('/').filter(Boolean).map((p) => {
    try { return decodeURIComponent(p); } catch { return p; }
  });
  return { parts, query: new URLSearchParams(qs) };
}

function route() {
  if (cleanup) {
    try { cleanup(); } catch (err) { ctx.error(err); }
    cleanup = null;
  }
  ctx.clearError();
  const { parts, query } = parseRoute();
  dbg.route = window.location.hash;
  dbg.ready = false;
  dbg.live = null;
  let name = parts[0] || 'runs';
  let render;
  let params = { query };
  if (name === 'runs' && parts[1]) {
    if (!/^\d+$/.test(parts[1])) return notFound(`No such run: ${parts[1]}`);
    name = 'run';
    render = renderRun;
    params = { id: Number(parts[1]), query };
  } else if (name === 'runs') {
    render = renderRuns;
  } else if (name === 'gyros' && parts[1]) {
    name = 'gyro';
    render = renderGyro;
    params = { serial: parts[1], query };
  } else if (name === 'models' && parts[1]) {
    name = 'model';
    render = renderModel;
    params = { model: parts[1], query };
  } else if (name === 'reports') {
    render = renderReports;
  } else if (name === 'compare') {
    render = renderCompare;
  } else {
    return notFound(`No such page: #/${parts.join('/')}`);
  }
  dbg.view = name;
  for (const a of document.querySelectorAll('[data-nav]')) {
    a.classList.toggle('active', a.dataset.nav === (name === 'run' || name === 'compare' ? 'runs' : name));
  }
  document.title = `servodrift — ${name === 'run' ? `run ${params.id}` : name === 'gyro' ? `gyro ${params.serial}` : name === 'model' ? `model ${params.model}` : name}`;
  cleanup = render(view, params, ctx) || null;
}

function notFound(msg) {
  dbg.view = 'not_found';
  clear(view).append(h('section', { class: 'card' }, h('h1', {}, 'Not found'), h('p', {}, msg, ' — ',
    h('a', { href: '#/runs' }, 'back to the runs'))));
}

const tokenForm = document.getElementById('token-form');
const tokenInput = document.getElementById('token-input');
tokenInput.value = getToken();
tokenForm.addEventListener('submit', (e) => {
  e.preventDefault();
  setToken(tokenInput.value.trim());
  route();
});

window.addEventListener('hashchange', route);
if (!window.location.hash) history.replaceState(null, '', '#/runs');
// The display time zone first (UTC if the service does not say), then the page.
api('api/v1/config').then((c) => {
  dbg.timezone = c && c.timezone ? c.timezone : 'UTC';
  if (!setTimeZone(dbg.timezone)) dbg.errors.push(`unknown time zone ${dbg.timezone}; showing UTC`);
}).catch(() => { dbg.timezone = 'UTC'; }).finally(route);
