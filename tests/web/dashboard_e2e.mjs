#!/usr/bin/env node
// Browser end-to-end test of the dashboard (web/): a real `servodrift serve --web-root web/dist`
// on a temp database and free ports, fed by the simulator — one complete 3-day campaign (fed
// from a CSV, fitted by the scheduler, reported) and one run streamed live — and Debian's
// chromium driven by playwright-core. Checks: the runs list shows both runs (and filters); the
// run page draws its plots with data (series-colour pixels on the canvases, not just axes); the
// live plot advances as samples arrive, pushed over the event stream without polling; the
// report link opens the HTML report; the gyro, model and reports pages render (a serial with '/' too); the
// compare page overlays the two campaigns ticked on the runs list with their delta table; a run
// with a hole lists it; the campaign card (admin token) adds a note that is marked on the plots,
// edits the metadata, aborts, deletes and restores the run after a confirm; the page makes no
// request off its own origin and logs no console error. Screenshots: tests/artifacts/web/.
//
//   (cd web && npm ci && npm run build) && node tests/web/dashboard_e2e.mjs
//
// Environment: SERVODRIFT_BIN (default build/release/servodrift), SERVODRIFT_ADMIN_TOKEN
// (default: random), CHROMIUM (default /usr/bin/chromium), E2E_TIMEOUT_S (default 170).
// Exit status 0 when every check passed, 1 otherwise (each failure is printed with its reason).
// Process, server, API and browser plumbing shared with tests/bench/dashboard_bench.mjs:
// tests/web/harness.mjs.

import { mkdirSync } from 'node:fs';
import { join } from 'node:path';
import {
  adminToken, bin, check, CheckError, chromiumPath, createHarness, loadChromium, missing, playwrightPackage, repo, webRoot,
} from './harness.mjs';

const artifacts = join(repo, 'tests', 'artifacts', 'web');
const timeoutS = Number(process.env.E2E_TIMEOUT_S || 170);
const { log, waitFor, run, runOk, cleanup, watchdog, makeTmp, api, startServer, createTable, launchBrowser } =
  createHarness({ timeoutS, what: 'the whole test' });

const COLORS = { x: '#1f6fb4', y: '#d9480f', nominal: '#1b1b1b' }; // web/src/plots.js
const MIN_SERIES_PIXELS = 150; // series-colour pixels a plot with data draws (axes draw none)
const LIVE_POINT_BOUND = 30000; // web/src/views/run/live_plots.js LIVE_MAX: points kept in the browser
const LIVE_SPEED = 600; // × real time for the live run (1 Hz data: 600 samples/s)

// ---- bookkeeping ----------------------------------------------------------------------------
const results = [];
let tmp = null;

async function step(name, fn) {
  const t0 = Date.now();
  try {
    await fn();
    results.push({ name, ok: true });
    log(`PASS ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
    return true;
  } catch (err) {
    results.push({ name, ok: false, err });
    log(`FAIL ${name}: ${err instanceof CheckError ? err.message : err.stack || err}`);
    return false;
  }
}

// ---- server and data ------------------------------------------------------------------------
let base = '';
let ingest = '';

async function runOf(gyro) {
  const r = await api(`api/v1/runs?gyro=${encodeURIComponent(gyro)}`);
  return r.runs && r.runs[0];
}

// ---- browser helpers ------------------------------------------------------------------------
/** Counts, on the canvas of plot `name`, pixels of each colour (L1 RGB distance ≤ 60, alpha ≥ 64)
 *  and all painted pixels; returns also a hash of the pixels. */
async function canvasStats(page, name, colors) {
  return page.evaluate(([plot, cols]) => {
    const canvas = document.querySelector(`[data-plot="${plot}"] canvas`);
    if (!canvas) return null;
    const { width, height } = canvas;
    const d = canvas.getContext('2d').getImageData(0, 0, width, height).data;
    const rgb = cols.map((hex) => [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16)));
    const counts = rgb.map(() => 0);
    let painted = 0;
    let hash = 2166136261;
    for (let i = 0; i < d.length; i += 4) {
      const a = d[i + 3];
      hash = Math.imul(hash ^ d[i] ^ (d[i + 1] << 8) ^ (d[i + 2] << 16) ^ (a << 24), 16777619) >>> 0;
      if (a === 0) continue;
      painted += 1;
      if (a < 64) continue;
      for (let k = 0; k < rgb.length; k += 1) {
        const [r, g, b] = rgb[k];
        if (Math.abs(d[i] - r) + Math.abs(d[i + 1] - g) + Math.abs(d[i + 2] - b) <= 60) counts[k] += 1;
      }
    }
    return { width, height, painted, counts, hash };
  }, [name, colors]);
}

async function expectPlotWithData(page, name, colorNames, minPixels = MIN_SERIES_PIXELS) {
  const info = await waitFor(`plot ${name} to hold data`, () => page.evaluate((n) => {
    const p = window.__dashboard && window.__dashboard.plots[n];
    return p && p.points > 0 ? p : null;
  }, name), { timeoutMs: 20000 });
  const colors = colorNames.map((c) => COLORS[c]);
  // the canvas is drawn on the next frame after setData: poll the pixels too
  const stats = await waitFor(`plot ${name} to draw its series (${colorNames.join(', ')})`, async () => {
    const s = await canvasStats(page, name, colors);
    return s && s.counts.every((c) => c >= minPixels) ? s : null;
  }, { timeoutMs: 10000 });
  return { info, stats };
}

const dbg = (page, expr) => page.evaluate(expr);

// ---- the test -------------------------------------------------------------------------------
async function main() {
  const absent = missing([
    ['servodrift binary', bin, 'build it (cmake --preset release && cmake --build build/release) or set SERVODRIFT_BIN'],
    ['web/dist/index.html', join(webRoot, 'index.html'), 'run `npm ci && npm run build` in web/'],
    ['web/dist/vendor/uPlot.iife.min.js', join(webRoot, 'vendor', 'uPlot.iife.min.js'), 'run `npm ci && npm run build` in web/'],
    ['chromium', chromiumPath, 'apt-get install chromium, or set CHROMIUM'],
    ['playwright-core', playwrightPackage, 'run `npm ci` in web/'],
  ]);
  if (absent) {
    log(`FAIL setup: ${absent}`);
    return false;
  }
  const chromium = loadChromium();
  mkdirSync(artifacts, { recursive: true });
  tmp = makeTmp('servodrift-web-e2e-');
  process.env.SERVODRIFT_ADMIN_TOKEN = adminToken;

  let complete = null; // the fed, fitted and reported run (the second campaign of E2E-100)
  let earlier = null; // the first campaign of E2E-100
  let live = null; // the streamed run
  let reportId = null;
  let holeRun = null; // the run with a hole (E2E-300), then aborted and deleted from the page
  let holeT0 = 0;
  const setupOk = await step('setup: server, two fitted campaigns of one gyro, a report and a live stream', async () => {
    ({ base, ingest } = await startServer(join(tmp, 'e2e.db')));
    const [tok1, tok2] = [(await createTable('E2E-T1')).ingest_token, (await createTable('E2E-T2')).ingest_token];
    const csv = join(tmp, 'campaign.csv');
    await runOk(['simulate', '--days', '3', '--rate-hz', '1', '--seed', '11', '--out', csv], 'simulate');
    await runOk(['feed', '--server', ingest, '--table', 'E2E-T1', '--gyro', 'E2E-100', '--new-gyro', '--token', tok1, '--quiet', csv], 'feed');
    complete = await waitFor('the scheduled fit of the fed campaign', async () => {
      const r = await runOf('E2E-100');
      return r && r.verdict && r.latest_fit && r.latest_fit.status === 'ok' ? r : null;
    }, { timeoutMs: 60000, intervalMs: 250 });
    log(`campaign run #${complete.id}: ${complete.samples} samples, verdict ${complete.verdict}`);
    // a second, later campaign of the same gyro on the same table (after finishing the first)
    await api(`api/v1/runs/${complete.id}/finish`, { method: 'POST', body: {}, token: adminToken });
    const csv2 = join(tmp, 'campaign2.csv');
    await runOk(['simulate', '--days', '3', '--rate-hz', '1', '--seed', '13', '--start', String(1767225600 + 5 * 86400), '--out', csv2], 'simulate 2');
    await runOk(['feed', '--server', ingest, '--table', 'E2E-T1', '--gyro', 'E2E-100', '--token', tok1, '--quiet', csv2], 'feed 2');
    earlier = complete;
    complete = await waitFor('the scheduled fit of the second campaign', async () => {
      const r = await runOf('E2E-100');
      return r && r.id !== earlier.id && r.verdict && r.latest_fit && r.latest_fit.status === 'ok' ? r : null;
    }, { timeoutMs: 60000, intervalMs: 250 });
    log(`second campaign run #${complete.id}: verdict ${complete.verdict}`);
    const rep = await api('api/v1/reports', { method: 'POST', body: {}, token: adminToken });
    reportId = rep.id;
    check(Number.isInteger(reportId), `POST /api/v1/reports: no id in ${JSON.stringify(rep).slice(0, 200)}`);
    run(['simulate', '--days', '3', '--rate-hz', '1', '--seed', '12', '--live', '--speed', String(LIVE_SPEED),
      '--server', ingest, '--table', 'E2E-T2', '--gyro', 'E2E/200', '--new-gyro', '--token', tok2], { name: 'live simulate' });
    live = await waitFor('the live run to have samples', async () => {
      const r = await runOf('E2E/200');
      return r && r.samples > 0 ? r : null;
    }, { timeoutMs: 20000 });
    log(`live run #${live.id} streaming at ${LIVE_SPEED}× real time`);
  });
  if (!setupOk) return false;

  await step('static files: index.html and vendored uPlot served with ETag, 304 on If-None-Match', async () => {
    const res = await fetch(base);
    check(res.status === 200, `GET /: HTTP ${res.status}`);
    check((res.headers.get('content-type') || '').startsWith('text/html'), `GET /: content-type ${res.headers.get('content-type')}`);
    const html = await res.text();
    check(html.includes('vendor/uPlot.iife.min.js') && html.includes('app.js'), 'GET /: not the dashboard\'s index.html');
    const etag = res.headers.get('etag');
    check(etag, 'GET /: no ETag header');
    const again = await fetch(base, { headers: { 'If-None-Match': etag } });
    check(again.status === 304, `GET / with If-None-Match: HTTP ${again.status}, expected 304`);
    const js = await fetch(new URL('vendor/uPlot.iife.min.js', base));
    check(js.status === 200 && (await js.text()).includes('uPlot'), `GET /vendor/uPlot.iife.min.js: HTTP ${js.status}`);
  });

  const browser = await launchBrowser(chromium);
  const context = await browser.newContext({ viewport: { width: 1400, height: 1000 } });
  const problems = [];
  const origin = new URL(base).origin;
  const requests = [];
  const watch = (page) => {
    page.on('console', (m) => {
      if (m.type() === 'error') problems.push(`console error on ${page.url()}: ${m.text()} ${JSON.stringify(m.location())}`);
    });
    page.on('pageerror', (e) => problems.push(`uncaught exception on ${page.url()}: ${e.message}`));
    page.on('request', (r) => {
      const u = r.url();
      requests.push(u);
      if (!u.startsWith(`${origin}/`) && !u.startsWith('data:') && !u.startsWith('blob:')) problems.push(`request off the page's origin: ${u}`);
    });
  };
  context.on('page', watch);
  const statuses = new Map();
  context.on('response', (r) => statuses.set(r.url(), r.status()));
  const page = await context.newPage();
  page.setDefaultTimeout(20000);
  const shot = (name) => page.screenshot({ path: join(artifacts, name), fullPage: true });

  await step('runs list shows the runs with stage, progress and verdict, and filters by gyro and status', async () => {
    await page.goto(`${base}#/runs`);
    for (const r of [earlier, complete, live]) await page.locator(`tr[data-run="${r.id}"]`).waitFor();
    const row = page.locator(`tr[data-run="${complete.id}"]`);
    const verdict = await row.locator('[data-verdict]').getAttribute('data-verdict');
    check(verdict === complete.verdict, `run #${complete.id}: verdict badge ${verdict}, API says ${complete.verdict}`);
    check((await row.innerText()).includes('E2E-100'), `run #${complete.id}: row lacks the gyro serial`);
    check(await row.locator('.progress').count() === 1, 'no progress bar in the run row');
    const liveRow = await page.locator(`tr[data-run="${live.id}"]`).innerText();
    check(liveRow.includes('E2E/200') && /warming up|fitting|evaluating|waiting/i.test(liveRow), `live run row: ${liveRow}`);
    await shot('runs.png');
    // the search box: any part of a serial, model or table, in any case
    await page.locator('input[name="q"]').fill('e2e-1');
    await waitFor('the search to leave only the runs of E2E-100', async () => {
      const ids = await dbg(page, () => window.__dashboard.runs && window.__dashboard.runs.ids);
      return ids && ids.length === 2 && ids.includes(complete.id) && ids.includes(earlier.id) && (await page.locator('tr[data-run]').count()) === 2;
    });
    await page.locator('select[name="status"]').selectOption('finished');
    await waitFor('the status filter to leave the finished run', async () => {
      const ids = await dbg(page, () => window.__dashboard.runs && window.__dashboard.runs.ids);
      return ids && ids.length === 1 && ids[0] === earlier.id && (await page.locator('tr[data-run]').count()) === 1;
    });
    check(page.url().includes('q=e2e-1') && page.url().includes('status=finished'), `filters not in the URL: ${page.url()}`);
  });

  await step('run page of the fitted campaign: plots with data, nominal curve, Table-1 and coefficients', async () => {
    await page.goto(`${base}#/runs/${complete.id}`);
    await waitFor('the fit to load', () => dbg(page, () => window.__dashboard.fit && window.__dashboard.fit.status === 'ok'));
    for (const [name, colors] of [['live_x', ['x']], ['live_y', ['y']], ['phase', ['x', 'nominal']],
      ['nominal_x', ['x', 'nominal']], ['nominal_y', ['y', 'nominal']], ['residuals', ['x', 'y']], ['allan', ['x', 'y']]]) {
      const { info, stats } = await expectPlotWithData(page, name, colors);
      log(`  ${name}: ${info.points} points, series pixels ${stats.counts.join('/')} of ${stats.width}×${stats.height}`);
    }
    const nominal = await dbg(page, () => window.__dashboard.plots.nominal_x.series.map((s) => s.points));
    check(nominal.length === 2 && nominal[0] > 100 && nominal[1] > 100, `nominal_x: measured/nominal point counts ${nominal}`);
    const t1 = await page.locator('table.table1 tbody tr').allInnerTexts();
    check(t1.length === 2 && t1.every((r) => /\d\.\d+/.test(r)), `Table-1 rows: ${JSON.stringify(t1)}`);
    const coeffs = await page.locator('table.coeffs').innerText();
    check(/α0[\s\S]*±[\s\S]*β2/.test(coeffs), `coefficient table lacks values with standard errors: ${coeffs.slice(0, 200)}`);
    // the model formula is typeset (superscripts, Unicode), never raw TeX
    const body = await page.locator('main').innerText();
    check(!body.includes('^{') && !/\\[a-z]+/.test(body), 'the run page shows raw TeX (^{…} or \\name)');
    check(await page.locator('main sup').count() >= 2, 'the model formula has no superscripts');
    const drift = await page.locator('table.drift').innerText();
    check(['a0', 'a1', 'a2', 'b0', 'b1', 'b2'].every((k) => drift.includes(k)) && drift.includes('±'), `drift table: ${drift.slice(0, 200)}`);
    const checks = await page.locator('table.checks [data-verdict]').count();
    check(checks >= 2, `verdict checks: ${checks} rows`);
    const header = await page.locator('.run-header').innerText();
    check(header.includes('E2E-100') && header.toLowerCase().includes(complete.verdict), `run header: ${header.slice(0, 300)}`);
    const link = await page.locator('#run-report-link').getAttribute('href');
    const rep = await fetch(new URL(link, page.url()));
    check(rep.status === 200 && (rep.headers.get('content-type') || '').startsWith('text/html'), `run report link ${link}: HTTP ${rep.status}`);
    await shot('run-complete.png');
  });

  await step('live plot advances as samples arrive, pushed over the event stream (no polling)', async () => {
    const before = requests.length;
    await page.goto(`${base}#/runs/${live.id}`);
    await waitFor('the live stream to open', () => dbg(page, () => window.__dashboard.live && window.__dashboard.live.state === 'open'));
    check(requests.slice(before).some((u) => u.includes(`/api/v1/runs/${live.id}/live`)), 'no request to the live event stream');
    // '● live' while the run's data arrive (its stream.state), not merely while connected.
    const badge = await waitFor('the live badge', () => page.locator('.live-state').evaluate((e) => ({ text: e.textContent, state: e.dataset.liveState }))
      .then((b) => (b.state === 'live' ? b : null)));
    check(badge.text === '● live', `live badge of a streaming run: ${JSON.stringify(badge)}`);
    const stream = (await api(`api/v1/runs/${live.id}`)).stream;
    check(stream && stream.state === 'live' && stream.last_sample_age_s < stream.stall_after_s, `stream of the live run: ${JSON.stringify(stream)}`);
    await expectPlotWithData(page, 'live_x', ['x']);
    await expectPlotWithData(page, 'live_y', ['y']);
    await expectPlotWithData(page, 'phase', ['x']);
    const a = await dbg(page, () => ({ ...window.__dashboard.live, xMax: window.__dashboard.plots.live_x.xMax }));
    const pixA = await canvasStats(page, 'live_x', [COLORS.x]);
    await shot('run-live-1.png');
    const mark = requests.length;
    const b = await waitFor('pushed samples to advance the live plot by ≥ 60 s of data', () => dbg(page, () => ({
      ...window.__dashboard.live, xMax: window.__dashboard.plots.live_x.xMax,
    })).then((s) => (s.pushedPoints > a.pushedPoints && s.lastT >= a.lastT + 60 && s.xMax >= a.lastT + 60 ? s : null)), { timeoutMs: 30000 });
    log(`  live: last sample +${(b.lastT - a.lastT).toFixed(0)} s of data, ${b.pushedPoints - a.pushedPoints} points pushed in ${b.events - a.events} events, ${b.points} shown`);
    // the page follows the server: what the server has now reaches the plot
    const serverLast = (await api(`api/v1/runs/${live.id}`)).last_t;
    await waitFor(`the live plot to reach the server's last sample ${serverLast}`, () => dbg(page, () => window.__dashboard.plots.live_x.xMax).then((x) => x >= serverLast), { timeoutMs: 15000 });
    const polled = requests.slice(mark).filter((u) => /\/api\/v1\/runs\/\d+\/samples/.test(u));
    const refetches = (await dbg(page, () => window.__dashboard.live.refetches)) - a.refetches;
    // Below the page's point bound it has no reason to fetch samples at all: any request
    // to the samples route would be polling. (Above it, one re-fetch per crossing.)
    const allowed = b.points < LIVE_POINT_BOUND ? 0 : refetches;
    check(polled.length <= allowed, `the page polled the samples route ${polled.length} times while live (${b.points} points shown, bound re-fetches: ${refetches})`);
    const pixB = await canvasStats(page, 'live_x', [COLORS.x]);
    check(pixB.hash !== pixA.hash, 'the live θx canvas did not change while samples arrived');
    check(pixB.counts[0] >= MIN_SERIES_PIXELS, `live θx canvas: ${pixB.counts[0]} series pixels`);
    const bounded = await dbg(page, () => window.__dashboard.live.points);
    check(bounded <= 40000, `live buffer holds ${bounded} points (bound exceeded)`);
    await shot('run-live-2.png');
  });

  await step('reports page lists the report and its HTML link opens', async () => {
    await page.goto(`${base}#/reports`);
    const link = page.locator(`tr[data-report="${reportId}"] a.report-html`);
    await link.waitFor();
    await shot('reports.png');
    const [popup] = await Promise.all([context.waitForEvent('page'), link.click()]);
    await popup.waitForLoadState('load');
    check(popup.url().endsWith(`/api/v1/reports/${reportId}.html`), `the link opened ${popup.url()}`);
    check(statuses.get(popup.url()) === 200, `report HTML: HTTP ${statuses.get(popup.url())}`);
    const info = await popup.evaluate(() => ({ type: document.contentType, svgs: document.querySelectorAll('svg').length, text: document.body.innerText }));
    check(info.type === 'text/html', `report content type ${info.type}`);
    check(info.text.includes('E2E-100'), 'the report does not name gyro E2E-100');
    check(info.svgs > 0, 'the report has no figures (svg)');
    await popup.screenshot({ path: join(artifacts, 'report.png'), fullPage: false });
    await popup.close();
  });

  await step('gyro page shows both campaigns over time with their verdicts', async () => {
    await page.goto(`${base}#/gyros/E2E-100`);
    // one campaign: one filled marker per series (a few dozen pixels each; an empty plot has none)
    const std = await expectPlotWithData(page, 'gyro_std', ['x', 'y'], 20);
    check(std.info.series.every((s) => s.points === 2), `gyro_std: ${JSON.stringify(std.info.series)} (expected 2 campaigns per axis)`);
    await expectPlotWithData(page, 'gyro_bias', ['x', 'y'], 20);
    const rows = await page.locator('#gyro-campaigns tbody tr').allInnerTexts();
    check(rows.length === 2, `gyro campaigns table: ${rows.length} rows, expected 2`);
    check(rows[0].includes(`#${complete.id}`) && rows[1].includes(`#${earlier.id}`), `campaign rows (newest first): ${JSON.stringify(rows)}`);
    check(rows.every((r) => /pass|marginal|fail/i.test(r)), `campaign rows lack verdicts: ${JSON.stringify(rows)}`);
    // the history card: one row per coefficient of GET …/history
    await page.locator('#gyro-history-table tbody tr').first().waitFor({ timeout: 10000 });
    const hist = await page.locator('#gyro-history-table tbody tr').allInnerTexts();
    check(hist.length === 10 && hist[0].startsWith('a0_deg_per_h'), `gyro history table: ${JSON.stringify(hist)}`);
    // ... and the chart of the first coefficient with points: one error bar per campaign point
    const withPoints = hist.map((r) => r.split('\t')).find((c) => Number(c[2]) > 0);
    if (withPoints) {
      const bars = await page.locator('#gyro-history-chart').getAttribute('data-error-bars');
      check(bars === withPoints[2], `gyro history chart: ${bars} error bars, expected ${withPoints[2]} (${withPoints[0]})`);
    }
    await shot('gyro.png');
  });
  await step('compare page: the two campaigns ticked on the runs list, overlaid in their colours, with the delta table', async () => {
    await page.goto(`${base}#/runs?q=e2e-1`);
    for (const r of [earlier, complete]) await page.locator(`tr[data-run="${r.id}"] input.pick`).check();
    const button = page.locator('#runs-compare');
    check(await button.isEnabled(), 'the compare button is disabled with two runs ticked');
    check((await button.innerText()).includes('(2)'), `compare button: ${await button.innerText()}`);
    await button.click();
    await waitFor('the compare page to load', () => dbg(page, () => {
      const c = window.__dashboard.compare;
      return window.__dashboard.ready && c && c.members === 2 ? c : null;
    }));
    check(page.url().endsWith(`#/compare?runs=${earlier.id},${complete.id}`), `the compare button opened ${page.url()}`);
    const c = await dbg(page, () => window.__dashboard.compare);
    check(c.reference === earlier.id && c.runs.join() === `${earlier.id},${complete.id}`, `compare members: ${JSON.stringify(c)}`);
    // Each overlay holds both members' data, each in its own colour (member 0 = COLORS.x, member
    // 1 = COLORS.y). The two simulated campaigns share their drift model, so their angle curves
    // coincide on screen and the later one covers the earlier: there, one colour is required;
    // their residuals (independent noise) must both show.
    for (const [name, both] of [['compare_theta_x', false], ['compare_theta_y', false], ['compare_resid_inner', true],
      ['compare_resid_outer', true], ['compare_allan_inner', false], ['compare_allan_outer', false]]) {
      const info = await waitFor(`plot ${name} to hold data`, () => page.evaluate((n) => {
        const p = window.__dashboard.plots[n];
        return p && p.points > 0 ? p : null;
      }, name));
      const curves = info.series.filter((s) => !/ (low|high)$/.test(s.label));
      check(curves.length === 2 && curves.every((s) => s.points > 0), `${name}: series ${JSON.stringify(info.series)}`);
      const stats = await waitFor(`plot ${name} to draw its members`, async () => {
        const st = await canvasStats(page, name, [COLORS.x, COLORS.y]);
        const enough = st && (both ? st.counts.every((n) => n >= MIN_SERIES_PIXELS) : st.counts.some((n) => n >= MIN_SERIES_PIXELS));
        return enough ? st : null;
      }, { timeoutMs: 10000 });
      log(`  ${name}: ${info.points} points, member pixels ${stats.counts.join('/')}`);
    }
    // The legend names both members.
    const legend = await page.locator('[data-plot="compare_resid_inner"] .u-legend').innerText();
    check(legend.includes(`#${earlier.id} E2E-100`) && legend.includes(`#${complete.id} E2E-100`), `legend: ${legend.slice(0, 200)}`);
    // The coefficient table: 9 coefficients × (reference, member, delta, z), deltas as the API says.
    const table = page.locator('#compare-table');
    check(await table.getAttribute('data-members') === '2', `compare table members: ${await table.getAttribute('data-members')}`);
    const rows = await page.locator('#compare-table tbody tr').count();
    check(rows === 9, `compare table: ${rows} rows, expected 9`);
    const heads = await page.locator('#compare-table thead th').allInnerTexts();
    check(heads.length === 2 + 1 + 3 && heads[2].includes('reference') && heads[4].startsWith('Δ'), `compare table head: ${JSON.stringify(heads)}`);
    const deltas = await page.locator('#compare-table td[data-delta="value"]').count();
    check(deltas === 9, `compare table: ${deltas} delta cells with a value, expected 9`);
    const api2 = await api(`api/v1/compare?runs=${earlier.id},${complete.id}`);
    const a0 = api2.table.find((r) => r.key === 'a0_deg_per_h').members;
    check(Math.abs(a0[1].delta - (a0[1].value - a0[0].value)) < 1e-12 && a0[1].z === a0[1].delta / a0[1].delta_se, `a0 row: ${JSON.stringify(a0)}`);
    const zText = await page.locator('#compare-table tr[data-key="a0_deg_per_h"] td').last().innerText();
    check(/^-?\d/.test(zText), `a0 z cell: ${zText}`);
    await shot('compare.png');
    // The gyro page links its fitted runs to the same comparison.
    await page.goto(`${base}#/gyros/E2E-100`);
    const href = await page.locator('#gyro-compare-link').getAttribute('href');
    check(href === `#/compare?runs=${earlier.id},${complete.id}`, `gyro page compare link: ${href}`);
  });
  await step('model page: the fleet control charts of the gyro model, linked from the gyro page', async () => {
    // A run naming the model sets it on gyro E2E-100; finishing the second campaign's run makes
    // both campaigns count (the charts use finished runs).
    await api(`api/v1/runs/${complete.id}/finish`, { method: 'POST', body: {}, token: adminToken });
    await createTable('E2E-T3');
    await api('api/v1/runs', { method: 'POST', body: { gyro: 'E2E-100', table: 'E2E-T3', gyro_model: 'E2E-M' }, token: adminToken });
    await page.goto(`${base}#/gyros/E2E-100`);
    await page.reload(); // the same route as the step before: load it again, now with the model
    await page.locator('#gyro-model-link').click();
    await waitFor('the model page to load', () => dbg(page, () => {
      const m = window.__dashboard.model;
      return window.__dashboard.ready && m && m.model === 'E2E-M' && m.campaigns === 2;
    }));
    check(page.url().endsWith('#/models/E2E-M'), `model link opened ${page.url()}`);
    const a0 = await expectPlotWithData(page, 'model_a0', ['x'], 20);
    check(a0.info.series[0].points === 2, `model_a0: ${JSON.stringify(a0.info.series)} (expected 2 campaigns)`);
    await expectPlotWithData(page, 'model_a0_mr', ['x'], 5);
    await shot('model.png');
  });
  await step("a serial with '/' has a working gyro page (percent-encoded in the route)", async () => {
    await page.goto(`${base}#/gyros/${encodeURIComponent('E2E/200')}`);
    await waitFor('the gyro page of E2E/200 to load its run', () => dbg(page, () => {
      const g = window.__dashboard.gyro;
      return g && g.serial === 'E2E/200' && g.runs === 1;
    }));
    const rows = await page.locator('#gyro-campaigns tbody tr').allInnerTexts();
    check(rows.length === 1 && rows[0].includes(`#${live.id}`), `campaign rows of E2E/200: ${JSON.stringify(rows)}`);
  });

  await step('a run with a hole: shaded on the plots and listed with its missing time', async () => {
    const created = await api('api/v1/runs', { method: 'POST', body: { gyro: 'E2E-300', table: 'E2E-T1' }, token: adminToken });
    const t0 = 1767225600 + 20 * 86400;
    let csv = 't,theta_x,theta_y\n';
    for (let i = 0; i < 20000; i += 1) if (i < 1000 || i >= 1200) csv += `${t0 + i},${(i % 100) * 1e-3},0\n`; // 1 Hz, 200 s missing
    const res = await fetch(new URL(`api/v1/runs/${created.id}/samples`, base), {
      method: 'POST', headers: { 'Content-Type': 'text/csv', Authorization: `Bearer ${created.ingest_token}` }, body: csv,
    });
    check(res.status === 200, `POST samples with a hole: HTTP ${res.status}`);
    const g = await api(`api/v1/runs/${created.id}/gaps`);
    check(g.gaps.length === 1 && g.gaps[0].from === t0 + 999 && g.gaps[0].to === t0 + 1200, `gaps: ${JSON.stringify(g).slice(0, 300)}`);
    await page.goto(`${base}#/runs/${created.id}`);
    await waitFor('the run page to list the hole', () => page.locator('#run-gaps[data-gaps="1"]').count().then((n) => n === 1));
    const text = await page.locator('#run-gaps').innerText();
    check(/1 hole/.test(text) && text.includes('3 min 21 s'), `holes summary: ${text.slice(0, 300)}`);
    await shot('run-hole.png');
    holeRun = created.id;
    holeT0 = t0;
  });

  await step('campaign card (admin): a note marked on the plots, metadata edited, abort, delete and restore after a confirm', async () => {
    check(holeRun !== null, 'needs the run of the previous step');
    await page.evaluate((t) => localStorage.setItem('servodrift.token', t), adminToken);
    await page.goto(`${base}#/runs/${holeRun}`);
    await page.reload();
    await page.locator('#run-abort').waitFor();
    // a note at t0 + 500 s: listed, and marked on the live plots
    const when = new Date((holeT0 + 500) * 1000).toISOString().slice(0, 19).replace('T', ' ');
    await page.locator('#note-from').fill(when);
    await page.locator('#note-text').fill('table bumped at 14:02');
    await page.locator('#note-add').click();
    await page.locator('#notes-list li.note').first().waitFor();
    const notes = await api(`api/v1/runs/${holeRun}/notes`);
    check(notes.notes.length === 1 && notes.notes[0].t_from_s === holeT0 + 500 && notes.notes[0].text === 'table bumped at 14:02',
      `notes: ${JSON.stringify(notes).slice(0, 300)}`);
    await waitFor('the note to be marked on the θx plot', () => page.locator('[data-plot="live_x"] .u-over[data-notes="1"]').count().then((n) => n === 1));
    const marked = await waitFor('the note mark to be drawn', async () => {
      const st = await canvasStats(page, 'live_x', ['#6f42c1']);
      return st && st.counts[0] >= 100 ? st : null;
    }, { timeoutMs: 10000 });
    log(`  note mark: ${marked.counts[0]} pixels on live_x`);
    // metadata
    await page.locator('#metadata-edit').click();
    await page.locator('#metadata-text').fill('{"operator": "kim", "room": 2}');
    await page.locator('#metadata-save').click();
    await waitFor('the metadata to be shown', () => page.locator('#metadata-view').innerText().then((t) => t.includes('kim')));
    const meta = await api(`api/v1/runs/${holeRun}`);
    check(meta.metadata.operator === 'kim' && meta.metadata.room === 2, `metadata: ${JSON.stringify(meta.metadata)}`);
    // abort: nothing happens before the confirm
    await page.locator('#run-abort').click();
    await page.locator('#run-confirm-reason').fill('test ended early');
    check((await api(`api/v1/runs/${holeRun}`)).status === 'active', 'the run ended before the confirm');
    await page.locator('#run-confirm-yes').click();
    await page.locator('#run-delete').waitFor();
    const aborted = await api(`api/v1/runs/${holeRun}`);
    check(aborted.status === 'aborted' && aborted.lifecycle.finish_reason === 'test ended early', `after abort: ${aborted.status} ${JSON.stringify(aborted.lifecycle)}`);
    await shot('run-lifecycle.png');
    // delete, then restore
    await page.locator('#run-delete').click();
    await page.locator('#run-confirm-yes').click();
    await page.locator('#run-restore').waitFor();
    const listed = (await api('api/v1/runs?gyro=E2E-300')).runs.length;
    const withDeleted = (await api('api/v1/runs?gyro=E2E-300&include=deleted')).runs.length;
    check(listed === 0 && withDeleted === 1, `deleted run: ${listed} in the list, ${withDeleted} with include=deleted`);
    await page.locator('#run-restore').click();
    await page.locator('#run-confirm-yes').click();
    await page.locator('#run-archive').waitFor();
    check((await api('api/v1/runs?gyro=E2E-300')).runs.length === 1, 'the restored run is not listed');
  });

  await step('every page at 1400 and 400 px: no horizontal overflow, the run verdict on the first screen', async () => {
    const shots = join(repo, 'build', 'web-screenshots');
    mkdirSync(shots, { recursive: true });
    const pages = [['runs', '#/runs'], ['run', `#/runs/${complete.id}`], ['gyro', '#/gyros/E2E-100'], ['reports', '#/reports'],
      ['compare', `#/compare?runs=${earlier.id},${complete.id}`]];
    const bad = [];
    for (const width of [1400, 400]) {
      await page.setViewportSize({ width, height: width === 400 ? 800 : 1000 });
      for (const [name, hash] of pages) {
        await page.goto(`${base}${hash}`);
        await waitFor(`the ${name} page at ${width} px to load`, () => dbg(page, () => window.__dashboard.ready));
        if (name === 'run') await waitFor('the fit to load', () => dbg(page, () => window.__dashboard.fit && window.__dashboard.fit.status === 'ok'));
        // The debug state of the page before may still say ready: wait for this page's own parts.
        if (name === 'run') await page.locator('.run-header [data-verdict]').first().waitFor();
        if (name === 'compare') await waitFor('the comparison to load', () => dbg(page, () => window.__dashboard.compare && window.__dashboard.compare.members === 2));
        await page.waitForTimeout(300); // plots resize to the new width
        const m = await page.evaluate(() => ({ scroll: document.documentElement.scrollWidth, inner: window.innerWidth }));
        if (m.scroll > m.inner) {
          // Name the widest elements that stick out, to say what to fix.
          const wide = await page.evaluate(() => [...document.querySelectorAll('body *')]
            .map((e) => ({ e, r: e.getBoundingClientRect().right }))
            .filter((x) => x.r > window.innerWidth + 1)
            .sort((a, b) => b.r - a.r).slice(0, 4)
            .map((x) => `${x.e.tagName.toLowerCase()}${x.e.id ? `#${x.e.id}` : ''}${x.e.className && typeof x.e.className === 'string' ? `.${x.e.className.split(' ').join('.')}` : ''} (right ${Math.round(x.r)})`));
          bad.push(`${name} at ${width} px: scrollWidth ${m.scroll} > innerWidth ${m.inner}: ${wide.join(', ')}`);
        }
        if (name === 'run') {
          // Read in one evaluation: the header is redrawn on every run event (≤ 1/s), and a
          // locator's boundingBox between resolving and measuring can meet a detached badge (null).
          const box = await page.evaluate(() => {
            const e = document.querySelector('.run-header [data-verdict]');
            const r = e && e.getBoundingClientRect();
            return r && r.width > 0 ? { x: r.x, y: r.y, width: r.width, height: r.height } : null;
          });
          if (!box || box.x < 0 || box.x + box.width > m.inner || box.y + box.height > (width === 400 ? 800 : 1000)) {
            bad.push(`run verdict at ${width} px not on the first screen: ${JSON.stringify(box)}`);
          }
        }
        await page.screenshot({ path: join(shots, `${name}-${width}.png`), fullPage: true });
      }
    }
    await page.setViewportSize({ width: 1400, height: 1000 });
    check(bad.length === 0, bad.join('; '));
    log(`  screenshots in ${shots}`);
  });

  await step('no console errors, uncaught exceptions or off-origin requests', async () => {
    check(problems.length === 0, `${problems.length} problem(s):\n  ${problems.join('\n  ')}`);
  });
  return true;
}

let ok = false;
try {
  ok = await main();
} catch (err) {
  log(`FAIL: ${err.stack || err}`);
  ok = false;
} finally {
  await cleanup();
  clearTimeout(watchdog);
}
const failed = results.filter((r) => !r.ok).length;
const passed = results.length - failed;
log(`screenshots in ${artifacts}`);
process.stdout.write(`dashboard_e2e: ${passed} passed, ${failed} failed\n`);
process.exit(ok && failed === 0 ? 0 : 1);
