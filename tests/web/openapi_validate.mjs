// The OpenAPI document against real answers: starts `servodrift serve` on a temp database (as
// the e2e test does, tests/web/harness.mjs), reads GET /api/v1/openapi.json, makes a table, a
// run with three simulated days of samples (0.1 Hz: small, but the campaign fits), a manual fit
// and a report, then calls every operation of the document — successes and error cases (400,
// 401, 403, 404, 409, 415, 422), with named API keys of roles qa and viewer for the sign-off and
// the audit log, notes, archive/delete/restore and PATCH of a second (finished) run, the
// Idempotency-Key replay and conflict, the fleet charts of the run's model — and validates each answer against the document's schema for its status and
// media type with Ajv (JSON Schema 2020-12, ajv-formats). The SSE stream's event data are
// validated against the Run and Samples schemas. Fails with the operation, the status and Ajv's
// errors; also fails when an operation of the document was never answered with success, or an
// answer's status or media type is not documented.
//
//   node tests/web/openapi_validate.mjs      (SERVODRIFT_BIN: default build/release/servodrift;
//                                             OPENAPI_DUMP=DIR writes each 2xx body there)

import { execFileSync } from 'node:child_process';
import { createRequire } from 'node:module';
import { join } from 'node:path';
import { mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { createHarness, bin, webRoot, repo, adminToken, check, CheckError, missing } from './harness.mjs';

const require = createRequire(join(repo, 'web', 'package.json'));
const Ajv2020 = require('ajv/dist/2020').default;
const addFormats = require('ajv-formats').default;

const gone = missing([
  ['servodrift binary', bin, 'build it: cmake --build --preset release --target servodrift'],
  ['dashboard build', webRoot, 'build it: cd web && npm ci && npm run build'],
]);
if (gone) {
  console.error(`openapi_validate: ${gone}`);
  process.exit(1);
}

const { log, waitFor, runOk, cleanup, watchdog, makeTmp, startServer } =
  createHarness({ timeoutS: 90, what: 'the OpenAPI validation' });

let base = '';
let doc = null;
let ajv = null;
const validated = new Map(); // "METHOD path" -> Set of statuses seen
const failures = [];

/** JSON pointer escaping of one token. */
const esc = (s) => s.replace(/~/g, '~0').replace(/\//g, '~1');

/** The media type of a Content-Type header ("text/html; charset=utf-8" -> "text/html"). */
const mediaType = (h) => (h || '').split(';')[0].trim().toLowerCase();

/** Validates `value` against the schema at `pointer` of the document; records a failure. */
function validateAt(pointer, value, what) {
  let fn = ajv.getSchema(`openapi.json#${pointer}`);
  if (!fn) fn = ajv.compile({ $ref: `openapi.json#${pointer}` });
  if (!fn(value)) {
    failures.push(`${what}: ${ajv.errorsText(fn.errors, { separator: '\n    ' })}\n    body: ${JSON.stringify(value).slice(0, 300)}`);
    return false;
  }
  return true;
}

/**
 * Calls operation `path` (a path of the document, e.g. /api/v1/runs/{id}) with `params`
 * substituted, checks that the status and media type are documented, validates the body.
 * Returns { status, body (parsed JSON or text), headers }.
 */
async function call(method, path, { params = {}, query = {}, body, contentType, token = adminToken, expect, headers: extra = {} } = {}) {
  const op = doc.paths[path]?.[method.toLowerCase()];
  const what = `${method} ${path}`;
  check(op, `${what}: not in the document`);
  let url = path.replace(/\{(\w+)\}/g, (_, k) => encodeURIComponent(String(params[k])));
  const qs = new URLSearchParams(query).toString();
  if (qs) url += `?${qs}`;
  const headers = { ...extra };
  if (token) headers.Authorization = `Bearer ${token}`;
  let payload = body;
  if (body !== undefined && typeof body !== 'string') {
    payload = JSON.stringify(body);
    headers['Content-Type'] = 'application/json';
  }
  if (contentType) headers['Content-Type'] = contentType;
  const res = await fetch(new URL(url.slice(1), base), { method, headers, body: payload });
  const text = await res.text();
  const status = res.status;
  const label = `${what} -> ${status}`;
  if (expect !== undefined && status !== expect) {
    failures.push(`${label}: expected ${expect}: ${text.slice(0, 300)}`);
  }
  const response = op.responses[String(status)] || op.responses.default;
  const media = mediaType(res.headers.get('content-type'));
  let parsed = text;
  if (!response) {
    failures.push(`${label}: status not documented (${Object.keys(op.responses).join(', ')})`);
  } else if (!response.content?.[media]) {
    failures.push(`${label}: media type ${media} not documented (${Object.keys(response.content || {}).join(', ')})`);
  } else {
    if (media === 'application/json') {
      try {
        parsed = JSON.parse(text);
      } catch {
        failures.push(`${label}: not JSON: ${text.slice(0, 200)}`);
      }
    }
    const key = String(op.responses[String(status)] ? status : 'default');
    if (validateAt(`/paths/${esc(path)}/${method.toLowerCase()}/responses/${key}/content/${esc(media)}/schema`, parsed, label)) {
      if (!validated.has(what)) validated.set(what, new Set());
      validated.get(what).add(status);
    }
  }
  if (process.env.OPENAPI_DUMP && status < 300) {
    mkdirSync(process.env.OPENAPI_DUMP, { recursive: true });
    writeFileSync(join(process.env.OPENAPI_DUMP, `${method}${path.replace(/[^\w]+/g, '_')}.${status}.txt`), text);
  }
  return { status, body: parsed, headers: res.headers };
}

/** Reads the SSE stream until a run and a samples event arrived; validates their data. */
async function liveEvents(runId) {
  const path = '/api/v1/runs/{id}/live';
  const ctl = new AbortController();
  const res = await fetch(new URL(`api/v1/runs/${runId}/live?after=0&max_points=50`, base),
    { headers: { Authorization: `Bearer ${adminToken}` }, signal: ctl.signal });
  check(res.status === 200, `GET ${path}: ${res.status}`);
  const media = mediaType(res.headers.get('content-type'));
  const op = doc.paths[path].get;
  check(op.responses['200'].content[media], `GET ${path}: media type ${media} not documented`);
  const seen = new Set();
  let buf = '';
  const reader = res.body.getReader();
  const dec = new TextDecoder();
  const end = Date.now() + 15000;
  while (seen.size < 2 && Date.now() < end) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += dec.decode(value, { stream: true });
    let cut;
    while ((cut = buf.indexOf('\n\n')) >= 0) {
      const block = buf.slice(0, cut);
      buf = buf.slice(cut + 2);
      const event = /^event: (\w+)$/m.exec(block)?.[1];
      const data = block.split('\n').filter((l) => l.startsWith('data: ')).map((l) => l.slice(6)).join('\n');
      if (!event || !data) continue;
      const schema = { run: 'Run', samples: 'Samples' }[event];
      check(schema, `GET ${path}: undocumented event ${event}`);
      validateAt(`/components/schemas/${schema}`, JSON.parse(data), `GET ${path} event ${event}`);
      seen.add(event);
    }
  }
  ctl.abort();
  await reader.cancel().catch(() => {});
  check(seen.size === 2, `GET ${path}: events seen: ${[...seen].join(', ') || 'none'}`);
  validated.set(`GET ${path}`, new Set([200]));
}

/**
 * Redocly CLI's recommended rules (tests/web/redocly.yaml) on the served document: no error and
 * no warning.
 */
function lint(document, tmp) {
  const file = join(tmp, 'openapi.json');
  writeFileSync(file, JSON.stringify(document, null, 1));
  const cli = join(repo, 'web', 'node_modules', '@redocly', 'cli', 'bin', 'cli.js');
  let out = '';
  try {
    out = execFileSync(process.execPath, [cli, 'lint', '--config', join(repo, 'tests', 'web', 'redocly.yaml'),
      '--format', 'json', file], { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'] });
  } catch (err) {
    out = err.stdout || '';
    if (!out) throw new CheckError(`redocly lint failed: ${String(err.stderr).slice(-800)}`);
  }
  const report = JSON.parse(out);
  const { errors = 0, warnings = 0 } = report.totals || {};
  for (const p of report.problems || []) {
    failures.push(`redocly ${p.severity} ${p.ruleId}: ${p.message} at ${p.location?.[0]?.pointer}`);
  }
  log(`redocly lint (recommended): ${errors} errors, ${warnings} warnings`);
}

async function main() {
  process.env.SERVODRIFT_ADMIN_TOKEN = adminToken;
  const tmp = makeTmp('servodrift-openapi-');
  ({ base } = await startServer(join(tmp, 'db.sqlite')));

  // The document itself.
  const r0 = await fetch(new URL('api/v1/openapi.json', base));
  doc = await r0.json();
  check(doc.openapi === '3.1.0', `openapi: ${doc.openapi}`);
  ajv = new Ajv2020({ strict: false, allErrors: true, validateSchema: false });
  addFormats(ajv);
  ajv.addSchema(doc, 'openapi.json');
  await call('GET', '/api/v1/openapi.json', { expect: 200 });
  lint(doc, tmp);

  // Service.
  await call('GET', '/healthz', { expect: 200 });
  await call('GET', '/readyz', { expect: 200 });
  await call('GET', '/metrics', { expect: 200 });

  // Tables.
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T1', latitude_deg: 39.9 }, expect: 201 });
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T1', latitude_deg: 39.9 }, expect: 409 });
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T2' }, expect: 400 });
  await call('POST', '/api/v1/tables', { body: '{not json', contentType: 'application/json', expect: 400 });
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T3', latitude_deg: 1 }, token: null, expect: 401 });
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T3', latitude_deg: 1 }, token: 'x'.repeat(32), expect: 401 });
  await call('GET', '/api/v1/tables', { expect: 200 });
  await call('POST', '/api/v1/tables/{name}/token', { params: { name: 'OA-T1' }, expect: 200 });
  await call('POST', '/api/v1/tables/{name}/token', { params: { name: 'nope' }, expect: 404 });

  // Profiles.
  // With aging alarm limits of the gyro history (limits.aging): a0 may age by
  // 0.002 °/h per 30 days.
  const limits = { residual_std_inner_arcsec: 5, residual_std_outer_arcsec: 5,
    aging: { a0_deg_per_h: { max_slope_per_30d: 0.002 }, b0_deg_per_h: { max_jump: 1 } } };
  await call('PUT', '/api/v1/profiles/{model}', { params: { model: 'OA-M' }, body: { limits }, expect: 200 });
  await call('PUT', '/api/v1/profiles/{model}', { params: { model: 'OA-M' }, body: { limits: { nope: 1 } }, expect: 400 });
  const badAging = await call('PUT', '/api/v1/profiles/{model}', { params: { model: 'OA-M' }, body: { limits: { aging: { a0: { max_jump: 1 } } } }, expect: 400 });
  check(/valid: a0_deg_per_h/.test(badAging.body?.error?.message ?? ''), `aging key refused without the list: ${JSON.stringify(badAging.body)}`);
  await call('GET', '/api/v1/profiles', { expect: 200 });

  // A run with three simulated days.
  const run = (await call('POST', '/api/v1/runs', {
    body: { gyro: 'OA-100', table: 'OA-T1', gyro_model: 'OA-M', metadata: { operator: 'openapi test' } }, expect: 201,
  })).body;
  await call('POST', '/api/v1/runs', { body: { gyro: 'OA-100', table: 'no-such-table' }, expect: 404 });
  await call('POST', '/api/v1/runs', { body: { gyro: 'OA-100', table: 'OA-T1', plan: { fit_h: -1 } }, expect: 400 });
  const csv = join(tmp, 'sim.csv');
  await runOk(['simulate', '--days', '3', '--rate-hz', '0.1', '--seed', '21', '--out', csv], 'simulate');
  const text = readFileSync(csv, 'utf8');
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: text, contentType: 'text/csv', token: run.ingest_token, expect: 200 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: text.split('\n').slice(0, 50).join('\n'), contentType: 'text/csv', token: run.ingest_token, expect: 200 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: 't,theta_x,theta_y\n1,2\nx,1,1\n', contentType: 'text/csv', expect: 400 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: '{"t": 1767225600.5, "theta_x": 0, "theta_y": 0}\n', contentType: 'application/x-ndjson', expect: 200 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: 'x', contentType: 'image/png', expect: 415 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: 999999 }, body: text.slice(0, 200), contentType: 'text/csv', expect: 404 });

  await call('GET', '/api/v1/runs', { query: { gyro: 'OA-100', limit: 10 }, expect: 200 });
  await call('GET', '/api/v1/runs', { query: { limit: 'x' }, expect: 400 });
  await call('GET', '/api/v1/runs', { token: null, expect: 200 });
  await call('GET', '/api/v1/runs/{id}', { params: { id: run.id }, expect: 200 });
  await call('GET', '/api/v1/runs/{id}', { params: { id: 999999 }, expect: 404 });
  await call('GET', '/api/v1/runs/{id}/samples', { params: { id: run.id }, query: { max_points: 100 }, expect: 200 });
  await call('GET', '/api/v1/runs/{id}/samples', { params: { id: run.id }, query: { max_points: 1 }, expect: 400 });
  const exported = await call('GET', '/api/v1/runs/{id}/samples', { params: { id: run.id }, query: { format: 'csv', to: 1767225600 + 3600 }, expect: 200 });
  check(String(exported.body).startsWith('t,theta_x,theta_y\n'), 'CSV export: no header');
  await call('GET', '/api/v1/runs/{id}/gaps', { params: { id: run.id }, expect: 200 });
  await call('GET', '/api/v1/runs/{id}/gaps', { params: { id: run.id }, query: { max_gaps: -1 }, expect: 400 });
  await liveEvents(run.id);
  await call('GET', '/api/v1/runs/{id}/live', { params: { id: 999999 }, expect: 404 });

  // Finishing the run completes its campaign window: the scheduler fits it.
  await call('POST', '/api/v1/runs/{id}/finish', { params: { id: run.id }, body: { status: 'running' }, expect: 400 });
  await call('POST', '/api/v1/runs/{id}/finish', { params: { id: run.id }, body: {}, expect: 200 });
  await call('POST', '/api/v1/runs/{id}/samples', { params: { id: run.id }, body: text.slice(0, 200), contentType: 'text/csv', expect: 409 });
  const fit = (await call('POST', '/api/v1/runs/{id}/fits', { params: { id: run.id }, body: { method: 'refined' }, expect: 201 })).body;
  await call('POST', '/api/v1/runs/{id}/fits', { params: { id: run.id }, body: { method: 'nope' }, expect: 400 });
  await call('POST', '/api/v1/runs/{id}/fits', { params: { id: run.id }, body: { fit: { from: 0, to: 1 } }, expect: 422 });
  await waitFor('the campaign fit of the finished run', async () => {
    const r = await fetch(new URL(`api/v1/runs/${run.id}`, base), { headers: { Authorization: `Bearer ${adminToken}` } });
    const j = await r.json();
    return j.schedule?.windows?.some((w) => w.key === 'campaign' && w.result);
  }, { timeoutMs: 40000, intervalMs: 250 });
  await call('GET', '/api/v1/runs/{id}', { params: { id: run.id }, expect: 200 });
  const fits = (await call('GET', '/api/v1/runs/{id}/fits', { params: { id: run.id }, expect: 200 })).body;
  await call('GET', '/api/v1/runs/{id}/fits', { params: { id: 999999 }, expect: 404 });
  for (const f of fits.fits) await call('GET', '/api/v1/fits/{fid}', { params: { fid: f.id }, expect: 200 });
  await call('GET', '/api/v1/fits/{fid}', { params: { fid: 999999 }, expect: 404 });
  await call('GET', '/api/v1/fits/{fid}/residuals', { params: { fid: fit.id }, query: { max_points: 200 }, expect: 200 });
  await call('GET', '/api/v1/fits/{fid}/residuals', { params: { fid: fit.id }, query: { max_points: 'x' }, expect: 400 });
  for (const f of fits.fits) await call('GET', '/api/v1/fits/{fid}/series', { params: { fid: f.id }, query: { max_points: 200 }, expect: 200 });
  await call('GET', '/api/v1/fits/{fid}/series', { params: { fid: 999999 }, expect: 404 });

  // Gyros.
  await call('GET', '/api/v1/gyros/{serial}', { params: { serial: 'OA-100' }, expect: 200 });
  await call('GET', '/api/v1/gyros/{serial}', { params: { serial: 'nope' }, expect: 404 });
  await call('GET', '/api/v1/gyros/{serial}/history', { params: { serial: 'OA-100' }, expect: 200 });
  await call('GET', '/api/v1/gyros/{serial}/history', { params: { serial: 'OA-100' }, query: { alpha: 2 }, expect: 400 });

  // Compare: the fitted run against a run without samples or fit (fit null), by run id and by
  // gyro (its newest fitted run); too few members, an unknown run.
  await call('POST', '/api/v1/tables', { body: { name: 'OA-TC', latitude_deg: 39.9 }, expect: 201 });
  const bare = (await call('POST', '/api/v1/runs', { body: { gyro: 'OA-101', table: 'OA-TC' }, expect: 201 })).body;
  const cmp = (await call('GET', '/api/v1/compare', { query: { runs: `${run.id},${bare.id}`, max_points: 300 }, expect: 200 })).body;
  check(cmp.members.length === 2 && cmp.members[0].fit && cmp.members[1].fit === null && cmp.table.length === 9,
    `GET compare: ${JSON.stringify(cmp).slice(0, 300)}`);
  await call('GET', '/api/v1/compare', { query: { runs: String(bare.id), gyros: 'OA-100' }, expect: 200 });
  await call('GET', '/api/v1/compare', { query: { runs: String(run.id) }, expect: 400 });
  await call('GET', '/api/v1/compare', { query: { runs: `${run.id},999999` }, expect: 404 });

  // Display settings (open).
  await call('GET', '/api/v1/config', { token: null, expect: 200 });

  // Notes of the run (one over the whole record kept, so the reports below list it).
  const { first_t: firstT, last_t: lastT } = (await call('GET', '/api/v1/runs/{id}', { params: { id: run.id }, expect: 200 })).body;
  const note = (await call('POST', '/api/v1/runs/{id}/notes', {
    params: { id: run.id }, body: { t_from_s: firstT + 3600, t_to_s: lastT, text: 'door opened\nlab at 23 °C', author: 'oa' }, expect: 201,
  })).body;
  check(note.author === 'oa' && note.t_to_s === lastT, `POST notes: ${JSON.stringify(note)}`);
  const note2 = (await call('POST', '/api/v1/runs/{id}/notes', { params: { id: run.id }, body: { t_from_s: firstT, text: 'instant' }, expect: 201 })).body;
  await call('POST', '/api/v1/runs/{id}/notes', { params: { id: run.id }, body: { t_from_s: 1767225600, text: '' }, expect: 400 });
  await call('POST', '/api/v1/runs/{id}/notes', { params: { id: run.id }, body: { t_from_s: 1767225600, text: 'x', colour: 'red' }, expect: 400 });
  await call('POST', '/api/v1/runs/{id}/notes', { params: { id: 999999 }, body: { t_from_s: 1767225600, text: 'x' }, expect: 404 });
  const notes = (await call('GET', '/api/v1/runs/{id}/notes', { params: { id: run.id }, expect: 200 })).body;
  check(notes.notes.length === 2 && notes.notes[0].id === note2.id, `GET notes: ${JSON.stringify(notes).slice(0, 200)}`);
  await call('GET', '/api/v1/runs/{id}/notes', { params: { id: 999999 }, expect: 404 });
  await call('DELETE', '/api/v1/notes/{nid}', { params: { nid: note2.id }, expect: 200 });
  await call('DELETE', '/api/v1/notes/{nid}', { params: { nid: note2.id }, expect: 404 });

  // Named API keys: a qa key signs the campaign off, a viewer key may not.
  const qa = (await call('POST', '/api/v1/keys', { body: { name: 'oa-qa', role: 'qa' }, expect: 201 })).body;
  const viewer = (await call('POST', '/api/v1/keys', { body: { name: 'oa-viewer', role: 'viewer' }, expect: 201 })).body;
  check(qa.key && qa.active && qa.role === 'qa', `POST keys: ${JSON.stringify(qa)}`);
  await call('POST', '/api/v1/keys', { body: { name: 'oa-qa', role: 'qa' }, expect: 409 });
  await call('POST', '/api/v1/keys', { body: { name: 'bad name', role: 'qa' }, expect: 400 });
  await call('POST', '/api/v1/keys', { body: { name: 'oa-x', role: 'root' }, expect: 400 });
  await call('POST', '/api/v1/keys', { body: { name: 'oa-x', role: 'qa' }, token: qa.key, expect: 403 });
  await call('GET', '/api/v1/keys', { expect: 200 });
  const signoff = (await call('POST', '/api/v1/runs/{id}/signoff', {
    params: { id: run.id }, body: { decision: 'accept', reason: 'reviewed the day-3 residuals' }, token: qa.key, expect: 201,
  })).body;
  check(signoff.actor === 'oa-qa' && signoff.role === 'qa', `POST signoff: ${JSON.stringify(signoff)}`);
  await call('POST', '/api/v1/runs/{id}/signoff', { params: { id: run.id }, body: { decision: 'maybe', reason: 'x' }, token: qa.key, expect: 400 });
  await call('POST', '/api/v1/runs/{id}/signoff', { params: { id: run.id }, body: { decision: 'accept', reason: 'x' }, token: viewer.key, expect: 403 });
  await call('POST', '/api/v1/runs/{id}/signoff', { params: { id: 999999 }, body: { decision: 'accept', reason: 'x' }, token: qa.key, expect: 404 });
  const signoffs = (await call('GET', '/api/v1/runs/{id}/signoffs', { params: { id: run.id }, token: viewer.key, expect: 200 })).body;
  check(signoffs.current?.id === signoff.id, `GET signoffs: ${JSON.stringify(signoffs).slice(0, 200)}`);
  await call('GET', '/api/v1/runs/{id}/signoffs', { params: { id: 999999 }, expect: 404 });
  const signed = (await call('GET', '/api/v1/runs/{id}', { params: { id: run.id }, expect: 200 })).body;
  check(signed.signoff?.id === signoff.id, `GET run: signoff ${JSON.stringify(signed.signoff)}`);
  const audit = (await call('GET', '/api/v1/audit', { query: { target: `run:${run.id}`, limit: 50 }, token: qa.key, expect: 200 })).body;
  check(audit.entries.some((e) => e.action === 'signoff.create'), `GET audit: ${JSON.stringify(audit).slice(0, 300)}`);
  await call('GET', '/api/v1/audit', { token: viewer.key, expect: 403 });
  await call('GET', '/api/v1/audit', { query: { limit: 'x' }, expect: 400 });
  await call('DELETE', '/api/v1/keys/{name}', { params: { name: 'oa-viewer' }, expect: 200 });
  await call('DELETE', '/api/v1/keys/{name}', { params: { name: 'oa-viewer' }, expect: 409 });
  await call('DELETE', '/api/v1/keys/{name}', { params: { name: 'nope' }, expect: 404 });
  await call('POST', '/api/v1/keys', { body: { name: 'oa-y', role: 'qa' }, token: viewer.key, expect: 401 });

  // Reports.
  const rep = (await call('POST', '/api/v1/reports', { body: {}, expect: 201 })).body;
  check(rep.report.models?.length === 1 && Array.isArray(rep.report.notes), `POST reports: models ${rep.report.models?.length}, notes ${rep.report.notes}`);
  await call('POST', '/api/v1/reports', { body: { since: 1000, until: 2000 }, expect: 422 });
  await call('POST', '/api/v1/reports', { body: { since: 'yesterday' }, expect: 400 });
  const berlin = (await call('POST', '/api/v1/reports', { body: { timezone: 'Europe/Berlin' }, expect: 201 })).body;
  check(berlin.report.meta.timezone === 'Europe/Berlin', `POST reports timezone: ${berlin.report.meta.timezone}`);
  await call('POST', '/api/v1/reports', { body: { timezone: 'Mars/Olympus' }, expect: 400 });
  await call('GET', '/api/v1/reports', { expect: 200 });
  await call('GET', '/api/v1/reports', { query: { limit: 0 }, expect: 400 });
  await call('GET', '/api/v1/reports/{id}', { params: { id: rep.id }, expect: 200 });
  await call('GET', '/api/v1/reports/{id}', { params: { id: 999999 }, expect: 404 });
  await call('GET', '/api/v1/reports/{id}.html', { params: { id: rep.id }, expect: 200 });
  await call('GET', '/api/v1/reports/{id}.html', { params: { id: 999999 }, expect: 404 });
  const runReport = (await call('GET', '/api/v1/runs/{id}/report', { params: { id: run.id }, expect: 200 })).body;
  check(runReport.notes?.length === 1 && runReport.campaigns[0]?.signoff?.id === signoff.id && runReport.campaigns[0]?.history_stats,
    `GET run report: notes ${runReport.notes?.length}, signoff ${JSON.stringify(runReport.campaigns[0]?.signoff)}`);
  await call('GET', '/api/v1/runs/{id}/report', { params: { id: 999999 }, expect: 404 });
  await call('GET', '/api/v1/runs/{id}/report.html', { params: { id: run.id }, expect: 200 });

  // Gyro models and the fleet control charts of the run's model.
  const models = (await call('GET', '/api/v1/models', { expect: 200 })).body;
  check(models.models.some((m) => m.model === 'OA-M' && m.campaigns >= 1), `GET models: ${JSON.stringify(models)}`);
  await call('GET', '/api/v1/models/{model}/spc', { params: { model: 'OA-M' }, expect: 200 });
  await call('GET', '/api/v1/models/{model}/spc', { params: { model: 'OA-M' }, query: { metrics: 'a0,std_x', rules: 'we', alpha: 0.1 }, expect: 200 });
  await call('GET', '/api/v1/models/{model}/spc', { params: { model: 'OA-M' }, query: { rules: '9' }, expect: 400 });
  await call('GET', '/api/v1/models/{model}/spc', { params: { model: 'nope' }, expect: 404 });

  // An aging gyro of model OA-M: three campaigns 30 days apart whose a0 grows
  // by 0.01 °/h each: the history's aging trend is over the profile's 0.002
  // per 30 days and raises the alarm; a query limit replaces the profile's.
  // (Its own serial, so the run-list filter checks below see OA-100 only.)
  for (const [i, a0] of [[0, 0.01], [1, 0.02], [2, 0.03]]) {
    const r = (await call('POST', '/api/v1/runs', { body: { gyro: 'OA-AGE', table: 'OA-T1', gyro_model: 'OA-M' }, expect: 201 })).body;
    const agedCsv = join(tmp, `aged${i}.csv`);
    await runOk(['simulate', '--days', '3', '--rate-hz', '0.1', '--seed', String(21 + i), '--a0', String(a0),
      '--start', String(1767225600 + i * 30 * 86400), '--out', agedCsv], 'simulate (aging)');
    await call('POST', '/api/v1/runs/{id}/samples', { params: { id: r.id }, body: readFileSync(agedCsv, 'utf8'), contentType: 'text/csv', token: r.ingest_token, expect: 200 });
    await call('POST', '/api/v1/runs/{id}/finish', { params: { id: r.id }, body: {}, expect: 200 });
    await call('POST', '/api/v1/runs/{id}/fits', { params: { id: r.id }, body: { method: 'refined' }, expect: 201 });
  }
  const aged = (await call('GET', '/api/v1/gyros/{serial}/history', { params: { serial: 'OA-AGE' }, expect: 200 })).body;
  const agingA0 = aged.coefficients?.a0_deg_per_h?.aging;
  check(aged.profile === 'OA-M' && agingA0?.slope_exceeds === true && agingA0?.limits?.slope_source === 'profile' &&
    aged.alarms?.some((a) => a.coefficient === 'a0_deg_per_h' && a.kind === 'slope' && a.limit_source === 'profile'),
  `history: no a0 aging alarm from the profile: ${JSON.stringify({ profile: aged.profile, aging: agingA0, alarms: aged.alarms })}`);
  const overridden = (await call('GET', '/api/v1/gyros/{serial}/history', { params: { serial: 'OA-AGE' }, query: { slope_limit: 'a0_deg_per_h:1' }, expect: 200 })).body;
  check(overridden.coefficients?.a0_deg_per_h?.aging?.slope_exceeds === false &&
    overridden.coefficients.a0_deg_per_h.aging.limits.slope_source === 'query',
  `history: the query limit did not replace the profile's: ${JSON.stringify(overridden.coefficients?.a0_deg_per_h?.aging?.limits)}`);
  await call('GET', '/api/v1/gyros/{serial}/history', { params: { serial: 'OA-AGE' }, query: { jump_limit: 'a0:1' }, expect: 400 });

  // Idempotency-Key: a replay gets the first answer, another body 422, a bad key 400.
  const idem = { 'Idempotency-Key': 'oa-table-4' };
  const t4 = await call('POST', '/api/v1/tables', { body: { name: 'OA-T4', latitude_deg: 10 }, headers: idem, expect: 201 });
  const t4again = await call('POST', '/api/v1/tables', { body: { name: 'OA-T4', latitude_deg: 10 }, headers: idem, expect: 201 });
  check(t4again.headers.get('idempotent-replayed') === 'true' && t4again.body.id === t4.body.id, 'Idempotency-Key: no replay');
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T5', latitude_deg: 10 }, headers: idem, expect: 422 });
  await call('POST', '/api/v1/tables', { body: { name: 'OA-T5', latitude_deg: 10 }, headers: { 'Idempotency-Key': 'a b' }, expect: 400 });

  // A second run's lifecycle: finish with a reason, PATCH, archive, delete, restore.
  const run2 = (await call('POST', '/api/v1/runs', { body: { gyro: 'OA-200', table: 'OA-T1' }, expect: 201 })).body;
  await call('POST', '/api/v1/runs/{id}/archive', { params: { id: run2.id }, expect: 409 });
  await call('DELETE', '/api/v1/runs/{id}', { params: { id: run2.id }, expect: 409 });
  const aborted = (await call('POST', '/api/v1/runs/{id}/finish', { params: { id: run2.id }, body: { status: 'aborted', reason: 'table fault' }, expect: 200 })).body;
  check(aborted.reason === 'table fault', `finish: ${JSON.stringify(aborted)}`);
  const patched = (await call('PATCH', '/api/v1/runs/{id}', { params: { id: run2.id }, body: { metadata: { operator: 'oa', shift: 2 } }, expect: 200 })).body;
  check(patched.metadata.shift === 2 && patched.lifecycle.finish_reason === 'table fault', `PATCH: ${JSON.stringify(patched)}`);
  await call('PATCH', '/api/v1/runs/{id}', { params: { id: run2.id }, body: { status: 'active' }, expect: 400 });
  await call('PATCH', '/api/v1/runs/{id}', { params: { id: run2.id }, body: { metadata: [] }, expect: 400 });
  await call('PATCH', '/api/v1/runs/{id}', { params: { id: 999999 }, body: { metadata: {} }, expect: 404 });
  const archived = (await call('POST', '/api/v1/runs/{id}/archive', { params: { id: run2.id }, expect: 200 })).body;
  check(archived.lifecycle.archived_at !== null, `archive: ${JSON.stringify(archived)}`);
  await call('POST', '/api/v1/runs/{id}/archive', { params: { id: 999999 }, expect: 404 });
  const hidden = (await call('GET', '/api/v1/runs', { query: { gyro: 'OA-200' }, expect: 200 })).body;
  check(hidden.runs.length === 0, 'an archived run is listed without include');
  const deleted = (await call('DELETE', '/api/v1/runs/{id}', { params: { id: run2.id }, expect: 200 })).body;
  check(deleted.lifecycle.purge_after > deleted.lifecycle.deleted_at, `DELETE: ${JSON.stringify(deleted.lifecycle)}`);
  await call('DELETE', '/api/v1/runs/{id}', { params: { id: 999999 }, expect: 404 });
  await call('POST', '/api/v1/runs/{id}/archive', { params: { id: run2.id }, expect: 409 });
  await call('POST', '/api/v1/runs/{id}/notes', { params: { id: run2.id }, body: { t_from_s: 1, text: 'x' }, expect: 409 });
  const listed = (await call('GET', '/api/v1/runs', { query: { gyro: 'OA-200', include: 'archived,deleted' }, expect: 200 })).body;
  check(listed.runs.length === 1 && listed.runs[0].lifecycle.deleted_at !== null, 'include=archived,deleted: the run is not listed');
  await call('POST', '/api/v1/runs/{id}/restore', { params: { id: run2.id }, expect: 200 });
  await call('POST', '/api/v1/runs/{id}/restore', { params: { id: 999999 }, expect: 404 });

  // The run list's filters.
  const filtered = (await call('GET', '/api/v1/runs', {
    query: { q: 'oa-1', status: 'FINISHED', stage: signed.stage.toUpperCase(), since: '2020-01-01T00:00:00Z', until: String(Math.ceil(Date.now() / 1000) + 60) }, expect: 200,
  })).body;
  check(filtered.runs.length === 1 && filtered.runs[0].id === run.id, `GET runs filters: ${filtered.runs.map((r) => `${r.id} ${r.stage}`).join(', ')}`);
  await call('GET', '/api/v1/runs', { query: { verdict: signed.verdict ?? 'pass', include: 'archived' }, expect: 200 });
  await call('GET', '/api/v1/runs', { query: { include: 'gone' }, expect: 400 });
  await call('GET', '/api/v1/runs', { query: { since: 'yesterday' }, expect: 400 });
  await call('GET', '/api/v1/runs', { query: { q: 'x'.repeat(129) }, expect: 400 });

  // Every operation answered with a documented success.
  for (const [path, ops] of Object.entries(doc.paths)) {
    for (const [method, op] of Object.entries(ops)) {
      const what = `${method.toUpperCase()} ${path}`;
      const ok = Object.keys(op.responses).filter((s) => s.startsWith('2'));
      const seen = validated.get(what);
      if (!seen || !ok.some((s) => seen.has(Number(s)))) failures.push(`${what}: no validated success answer (${ok.join(', ')})`);
    }
  }
  const statuses = [...validated.values()].reduce((n, s) => n + s.size, 0);
  log(`${validated.size} operations, ${statuses} (operation, status) pairs validated`);
}

let code = 0;
try {
  await main();
  if (failures.length) {
    for (const f of failures) console.error(`FAIL ${f}`);
    code = 1;
  } else {
    log('PASS: every answer matches the OpenAPI document');
  }
} catch (err) {
  for (const f of failures) console.error(`FAIL ${f}`);
  console.error(err instanceof CheckError ? `FAIL: ${err.message}` : err);
  code = 1;
} finally {
  clearTimeout(watchdog);
  await cleanup();
}
process.exit(code);
