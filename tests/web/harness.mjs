// Shared harness of the dashboard scripts (tests/web/dashboard_e2e.mjs and
// tests/bench/dashboard_bench.mjs): spawns the servodrift binary and reaps its children on
// exit, interrupt or a whole-run watchdog; polls conditions; starts `servodrift serve
// --web-root web/dist` on a temp database and free ports; calls the JSON API; launches Debian's
// chromium through playwright-core (loaded from web/node_modules). Not a test by itself.
//
//   import { createHarness, bin, webRoot } from './harness.mjs';
//   const h = createHarness({ timeoutS: 170, what: 'the whole test' });
//
// Environment: SERVODRIFT_BIN (default build/release/servodrift), SERVODRIFT_ADMIN_TOKEN
// (default: random), CHROMIUM (default /usr/bin/chromium).

import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import { existsSync, mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { randomBytes } from 'node:crypto';

export const repo = resolve(dirname(fileURLToPath(import.meta.url)), '..', '..');
export const bin = resolve(repo, process.env.SERVODRIFT_BIN || 'build/release/servodrift');
export const webRoot = join(repo, 'web', 'dist');
export const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';
export const playwrightPackage = join(repo, 'web', 'node_modules', 'playwright-core', 'package.json');
export const adminToken = process.env.SERVODRIFT_ADMIN_TOKEN || randomBytes(16).toString('hex');

/** A failed check: reported by its message alone (no stack). */
export class CheckError extends Error {}

export function check(cond, msg) {
  if (!cond) throw new CheckError(msg);
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** The first of [what, path, hint] whose path does not exist, as a message; null when all do. */
export function missing(prerequisites) {
  for (const [what, path, hint] of prerequisites) {
    if (!existsSync(path)) return `${what} not found at ${path}: ${hint}`;
  }
  return null;
}

/** playwright-core's chromium, resolved from web/package.json (web/node_modules). */
export function loadChromium() {
  return createRequire(join(repo, 'web', 'package.json'))('playwright-core').chromium;
}

/**
 * Bookkeeping of one script run. Installs handlers that kill the children on exit and clean up
 * on SIGINT/SIGTERM, and a watchdog that fails the run (exit 1) after timeoutS seconds (`what`
 * names the run in its message). checksAbortWaits: a CheckError thrown by a waitFor condition
 * ends the wait at once (otherwise it is retried like any other error until the timeout).
 */
export function createHarness({ timeoutS, what = 'the run', checksAbortWaits = false }) {
  const started = Date.now();
  const children = new Set();
  let browser = null;
  let tmp = null;
  let base = '';

  function log(msg) {
    process.stdout.write(`[${((Date.now() - started) / 1000).toFixed(1).padStart(5)} s] ${msg}\n`);
  }

  /** Polls fn() until it returns a truthy value; throws with `what` and the last value. */
  async function waitFor(waitWhat, fn, { timeoutMs = 30000, intervalMs = 200 } = {}) {
    const end = Date.now() + timeoutMs;
    let last;
    for (;;) {
      try {
        last = await fn();
        if (last) return last;
      } catch (err) {
        if (checksAbortWaits && err instanceof CheckError) throw err;
        last = err.message;
      }
      if (Date.now() > end) {
        throw new CheckError(`timed out after ${timeoutMs / 1000} s waiting for ${waitWhat} (last: ${JSON.stringify(last)?.slice(0, 300)})`);
      }
      await sleep(intervalMs);
    }
  }

  /** Spawns the servodrift binary; child.done resolves to { code, signal, stderr, stdout }. */
  function run(args, { name, capture = false } = {}) {
    const child = spawn(bin, args, { stdio: ['ignore', capture ? 'pipe' : 'ignore', 'pipe'] });
    children.add(child);
    let stderr = '';
    let stdout = '';
    child.stderr.on('data', (d) => { stderr = (stderr + d).slice(-8000); });
    if (capture) child.stdout.on('data', (d) => { stdout += d; });
    child.done = new Promise((res) => {
      child.on('exit', (code, signal) => { children.delete(child); res({ code, signal, stderr, stdout }); });
      child.on('error', (err) => { children.delete(child); res({ code: -1, signal: null, stderr: String(err), stdout }); });
    });
    child.label = name || args[0];
    child.stderrText = () => stderr;
    return child;
  }

  async function runOk(args, name) {
    const r = await run(args, { name }).done;
    check(r.code === 0, `${name}: exit ${r.code ?? r.signal}: ${r.stderr.trim().slice(-600)}`);
    return r;
  }

  async function stop(child, graceMs = 5000) {
    if (child.exitCode !== null || child.signalCode !== null) return;
    child.kill('SIGTERM');
    const done = await Promise.race([child.done, sleep(graceMs).then(() => null)]);
    if (done === null) {
      child.kill('SIGKILL');
      await child.done;
    }
  }

  /** Closes the browser, stops every child (SIGTERM, then SIGKILL) and removes the temp dir. */
  async function cleanup() {
    if (browser) {
      await browser.close().catch(() => {});
      browser = null;
    }
    await Promise.all([...children].map((c) => stop(c)));
    if (tmp) rmSync(tmp, { recursive: true, force: true });
    tmp = null;
  }

  process.on('exit', () => {
    for (const c of children) { try { c.kill('SIGKILL'); } catch { /* gone */ } }
  });
  for (const sig of ['SIGINT', 'SIGTERM']) {
    process.on(sig, async () => {
      log(`interrupted (${sig})`);
      await cleanup();
      process.exit(130);
    });
  }
  const watchdog = setTimeout(async () => {
    log(`FAIL: ${what} exceeded ${timeoutS} s`);
    await cleanup();
    process.exit(1);
  }, timeoutS * 1000);
  watchdog.unref();

  /** A temp directory, removed by cleanup(). */
  function makeTmp(prefix) {
    tmp = mkdtempSync(join(tmpdir(), prefix));
    return tmp;
  }

  /** Calls the API of the started server; throws a CheckError on a non-2xx status. */
  async function api(path, { method = 'GET', body, token } = {}) {
    const headers = { Accept: 'application/json' };
    if (token) headers.Authorization = `Bearer ${token}`;
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    const res = await fetch(new URL(path, base), { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    const text = await res.text();
    let json = null;
    try { json = JSON.parse(text); } catch { /* not JSON */ }
    if (!res.ok) throw new CheckError(`${method} ${path}: HTTP ${res.status} ${text.slice(0, 300)}`);
    return json;
  }

  /** `servodrift serve` on free loopback ports and database `db`; { server, base, ingest }. */
  async function startServer(db) {
    const server = run(['serve', '--http-listen', '127.0.0.1:0', '--ingest-listen', '127.0.0.1:0',
      '--db', db, '--web-root', webRoot], { name: 'server' });
    const m = await waitFor('the server\'s "listening http=… ingest=…" line', () => {
      if (server.exitCode !== null) throw new CheckError(`server exited ${server.exitCode}: ${server.stderrText().slice(-600)}`);
      return server.stderrText().match(/listening http=(\S+) ingest=(\S+) db=(\S+)/);
    }, { timeoutMs: 20000, intervalMs: 50 });
    base = `http://${m[1]}/`;
    log(`server: http=${m[1]} ingest=${m[2]}`);
    return { server, base, ingest: m[2] };
  }

  /** Creates table `name` (admin token); returns its JSON, which holds an ingest token. */
  async function createTable(name) {
    const t = await api('api/v1/tables', { method: 'POST', body: { name, latitude_deg: 39.9 }, token: adminToken });
    check(t && typeof t.ingest_token === 'string' && t.ingest_token, `table ${name}: no ingest token in ${JSON.stringify(t)}`);
    return t;
  }

  /** Launches headless chromium (closed by cleanup()). */
  async function launchBrowser(chromium) {
    browser = await chromium.launch({ executablePath: chromiumPath, headless: true, args: ['--no-sandbox'] });
    return browser;
  }

  return { log, waitFor, run, runOk, stop, cleanup, watchdog, makeTmp, api, startServer, createTable, launchBrowser };
}
