#!/usr/bin/env node
// Dashboard benchmark (issue: "Run page … smooth with 3 days at 10 Hz (the server decimates)").
// A real `servodrift serve --web-root web/dist` on a temp database and free ports; one run fed a
// 3-day 10 Hz record (2.59 M samples, build/bench-data/paper-3d-10hz.csv, else simulated) and
// fitted by the scheduler; a second run streamed live at 10 Hz × 60 (600 samples/s). Debian's
// chromium (headless, playwright-core) opens the run pages and measures:
//   - feed time of the record, time until the scheduled campaign fit is stored;
//   - big run page: time from navigation to __dashboard.ready and to every plot holding points
//     (cold, then a warm reload), points per plot, API bytes received, JS heap;
//   - frame intervals (requestAnimationFrame) and long tasks for 10 s idle and while zooming
//     (5 nested drag-selects on the θx plot, each timed from mouse-up until the zoomed data is
//     in the plot and a frame has been drawn);
//   - live run page for 15 s: frames, long tasks, points pushed, heap before/after.
// Prints a table and writes build/bench-data/dashboard.json. No thresholds on timings; exit 1
// when the page shows an error (__dashboard.errors, console errors, uncaught exceptions), a plot
// stays empty, or a step fails. Process, server, API and browser plumbing shared with the
// browser e2e test: tests/web/harness.mjs.
//
//   node tests/bench/dashboard_bench.mjs
//
// Environment: SERVODRIFT_BIN (default build/release/servodrift), SERVODRIFT_ADMIN_TOKEN
// (default: random), CHROMIUM (default /usr/bin/chromium), BENCH_TIMEOUT_S (whole run, default
// 400), BENCH_FIT_TIMEOUT_S (wait for the scheduled fit, default 240).

import { existsSync, mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { cpus } from 'node:os';
import { join } from 'node:path';
import {
  adminToken, bin, check, CheckError, chromiumPath, createHarness, loadChromium, missing, playwrightPackage, repo, sleep, webRoot,
} from '../web/harness.mjs';

const outDir = join(repo, 'build', 'bench-data');
const cachedCsv = join(outDir, 'paper-3d-10hz.csv');
const timeoutS = Number(process.env.BENCH_TIMEOUT_S || 400);
const fitTimeoutS = Number(process.env.BENCH_FIT_TIMEOUT_S || 240);
// a failed check inside a wait (a stored fit that failed, a page showing errors) ends it at once
const { log, waitFor, run, runOk, stop, cleanup, watchdog, makeTmp, api, startServer, createTable, launchBrowser } =
  createHarness({ timeoutS, what: 'the benchmark', checksAbortWaits: true });

const BIG_SAMPLES = 3 * 86400 * 10;
const BIG_PLOTS = ['live_x', 'live_y', 'phase', 'nominal_x', 'nominal_y', 'residuals', 'allan'];
const LIVE_PLOTS = ['live_x', 'live_y', 'phase'];
const IDLE_MS = 10000;
const LIVE_MS = 15000;
const LIVE_SPEED = 60; // 10 Hz × 60: 600 samples/s
const ZOOMS = 5;
const ZOOM_FRACTION = 0.25; // each drag selects the middle quarter of the shown range

// ---- bookkeeping ----------------------------------------------------------------------------
const problems = [];
let tmp = null;

const loadavg = () => readFileSync('/proc/loadavg', 'utf8').trim();

// ---- server and API -------------------------------------------------------------------------
let base = '';
let ingest = '';

async function createRun(table, gyro) {
  await createTable(table);
  const r = await api('api/v1/runs', {
    method: 'POST', token: adminToken,
    body: { gyro, table, plan: { warmup_h: 24, fit_h: 24, eval_h: 24 } },
  });
  check(Number.isInteger(r.id) && r.ingest_token, `POST /api/v1/runs: ${JSON.stringify(r)}`);
  return r;
}

// ---- in-page instrumentation (added before any page script runs) ------------------------------
function pageInstrumentation(expected) {
  // times (performance.now(), ms since navigation start) when the view is ready and when every
  // expected plot holds points
  const bench = { readyAt: null, plotsAt: null, expected };
  window.__bench = bench;
  const poll = () => {
    const d = window.__dashboard;
    const now = performance.now();
    if (d && d.ready && bench.readyAt === null) bench.readyAt = now;
    if (d && d.ready && bench.plotsAt === null && bench.expected.every((n) => d.plots[n] && d.plots[n].points > 0)) {
      bench.plotsAt = now;
    }
    if (bench.plotsAt === null) requestAnimationFrame(poll);
  };
  requestAnimationFrame(poll);

  // frame intervals and long tasks between start() and stop()
  let rec = null;
  const longObs = new PerformanceObserver((list) => {
    if (!rec) return;
    for (const e of list.getEntries()) rec.longTasks.push({ at: e.startTime, ms: e.duration });
  });
  try { longObs.observe({ type: 'longtask', buffered: false }); } catch { /* unsupported */ }
  let gen = 0; // a frame callback of an earlier recording still queued must not count
  const frame = (mine) => (ts) => {
    if (!rec || mine !== gen) return;
    if (rec.last !== null) rec.intervals.push(ts - rec.last);
    rec.last = ts;
    requestAnimationFrame(frame(mine));
  };
  bench.startFrames = () => {
    gen += 1;
    rec = { t0: performance.now(), last: null, intervals: [], longTasks: [] };
    requestAnimationFrame(frame(gen));
  };
  bench.stopFrames = () => {
    const r = rec;
    rec = null;
    const q = (a, p) => {
      if (!a.length) return null;
      const s = a.slice().sort((x, y) => x - y);
      return s[Math.min(s.length - 1, Math.floor(p * s.length))];
    };
    const dur = performance.now() - r.t0;
    const iv = r.intervals;
    const lt = r.longTasks.map((e) => e.ms);
    const thirds = [0, 0, 0]; // long-task ms in each third of the recording
    for (const e of r.longTasks) thirds[Math.min(2, Math.max(0, Math.floor(((e.at - r.t0) / dur) * 3)))] += e.ms;
    return {
      duration_ms: dur,
      frames: iv.length + (r.last !== null ? 1 : 0),
      fps: (iv.length / dur) * 1000,
      frame_p50_ms: q(iv, 0.5),
      frame_p95_ms: q(iv, 0.95),
      frame_max_ms: iv.length ? Math.max(...iv) : null,
      frames_over_50ms: iv.filter((v) => v > 50).length,
      long_tasks: lt.length,
      long_task_max_ms: lt.length ? Math.max(...lt) : 0,
      long_task_total_ms: lt.reduce((a, b) => a + b, 0),
      long_task_ms_by_third: thirds.map((v) => Math.round(v)),
    };
  };

  // one zoom: armed before the drag; done at the first frame after the θx plot got new data
  bench.armZoom = () => {
    const prev = window.__dashboard.plots.live_x;
    const z = { upAt: null, dataAt: null, frameAt: null, points: null, xMax: null };
    bench.zoom = z;
    document.addEventListener('mouseup', () => { z.upAt = performance.now(); }, { capture: true, once: true });
    const watch = () => {
      const cur = window.__dashboard.plots.live_x;
      if (z.upAt !== null && cur && cur !== prev && z.dataAt === null) {
        z.dataAt = performance.now();
        z.points = cur.points;
        z.xMax = cur.xMax;
        requestAnimationFrame(() => { z.frameAt = performance.now(); });
        return;
      }
      requestAnimationFrame(watch);
    };
    requestAnimationFrame(watch);
  };
}

// ---- measurements ---------------------------------------------------------------------------
function netTracker(cdp) {
  // response bytes per request, from CDP Network (body bytes as delivered, streams included)
  const reqs = new Map();
  cdp.on('Network.responseReceived', (e) => {
    const r = reqs.get(e.requestId) || { bytes: 0, encoded: 0 };
    r.url = e.response.url;
    r.status = e.response.status;
    reqs.set(e.requestId, r);
  });
  cdp.on('Network.dataReceived', (e) => {
    const r = reqs.get(e.requestId) || { bytes: 0, encoded: 0 };
    r.bytes += e.dataLength;
    reqs.set(e.requestId, r);
  });
  cdp.on('Network.loadingFinished', (e) => {
    const r = reqs.get(e.requestId);
    if (r) r.encoded = e.encodedDataLength;
  });
  return {
    reset() { reqs.clear(); },
    summary() {
      let api = 0; let apiN = 0; let stat = 0; let statN = 0; let live = 0;
      const byRoute = {};
      for (const r of reqs.values()) {
        if (!r.url) continue;
        const u = new URL(r.url);
        if (u.pathname.startsWith('/api/')) {
          if (/\/live$/.test(u.pathname)) live += r.bytes;
          else { api += r.bytes; apiN += 1; }
          const route = u.pathname.replace(/\/\d+/g, '/{id}');
          byRoute[route] = (byRoute[route] || 0) + r.bytes;
        } else {
          stat += r.bytes; statN += 1;
        }
      }
      return { api_bytes: api, api_requests: apiN, live_stream_bytes: live, static_bytes: stat, static_requests: statN, api_by_route: byRoute };
    },
  };
}

async function heap(cdp, { gc = true } = {}) {
  if (gc) await cdp.send('HeapProfiler.collectGarbage');
  const { metrics } = await cdp.send('Performance.getMetrics');
  const m = Object.fromEntries(metrics.map((x) => [x.name, x.value]));
  return { used_mb: m.JSHeapUsedSize / 2 ** 20, total_mb: m.JSHeapTotalSize / 2 ** 20 };
}

async function pageErrors(page, where) {
  const errs = await page.evaluate(() => (window.__dashboard ? window.__dashboard.errors.slice() : ['no __dashboard']));
  for (const e of errs) problems.push(`${where}: page error: ${e}`);
  return errs;
}

async function plotPoints(page) {
  return page.evaluate(() => Object.fromEntries(Object.entries(window.__dashboard.plots).map(([k, v]) => [k, v.points])));
}

/** Navigates (or reloads) and waits for ready + all expected plots with points. */
async function loadPage(page, cdp, net, url, expected, { reload = false } = {}) {
  net.reset();
  if (reload) await page.reload({ waitUntil: 'commit' });
  else await page.goto(url, { waitUntil: 'commit' });
  const b = await waitFor(`${url}: ready with points in ${expected.join(', ')}`, async () => {
    const s = await page.evaluate(() => window.__bench && { readyAt: window.__bench.readyAt, plotsAt: window.__bench.plotsAt });
    if (s && s.readyAt !== null) {
      const errs = await page.evaluate(() => window.__dashboard.errors.length);
      check(errs === 0, `${url}: the page shows errors: ${JSON.stringify(await page.evaluate(() => window.__dashboard.errors))}`);
    }
    return s && s.plotsAt !== null ? s : null;
  }, { timeoutMs: 30000, intervalMs: 50 });
  await sleep(300); // let the last requests settle for the byte count
  const points = await plotPoints(page);
  for (const n of expected) check(points[n] > 0, `${url}: plot ${n} is empty`);
  return { ready_ms: b.readyAt, all_plots_ms: b.plotsAt, points, net: net.summary(), heap: await heap(cdp) };
}

async function frames(page, ms) {
  await page.evaluate(() => window.__bench.startFrames());
  await sleep(ms);
  return page.evaluate(() => window.__bench.stopFrames());
}

async function zoomOnce(page) {
  const box = await page.locator('[data-plot="live_x"] .u-over').boundingBox();
  check(box && box.width > 100, `live_x: no plot area (${JSON.stringify(box)})`);
  const y = box.y + box.height / 2;
  const x1 = box.x + box.width * (0.5 - ZOOM_FRACTION / 2);
  const x2 = box.x + box.width * (0.5 + ZOOM_FRACTION / 2);
  await page.evaluate(() => window.__bench.armZoom());
  await page.mouse.move(x1, y);
  await page.mouse.down();
  await page.mouse.move(x2, y, { steps: 8 });
  await page.mouse.up();
  const z = await waitFor('the zoomed data in the θx plot', () => page.evaluate(() => (window.__bench.zoom.frameAt !== null ? window.__bench.zoom : null)), { timeoutMs: 20000, intervalMs: 20 });
  const info = await page.evaluate(() => ({ text: document.querySelector('.live-bar .muted').textContent }));
  const m = info.text.match(/([\d,]+) of ([\d,]+) samples( \(decimated\))?/);
  check(m, `zoom: no "zoomed: … of … samples" note (got "${info.text}")`);
  check(z.points > 0, 'zoom: the θx plot is empty after zooming');
  return {
    data_ms: z.dataAt - z.upAt,
    drawn_ms: z.frameAt - z.upAt,
    points: z.points,
    source_samples: Number(m[2].replace(/,/g, '')),
    decimated: Boolean(m[3]),
  };
}

// ---- the benchmark --------------------------------------------------------------------------
async function main() {
  const absent = missing([
    ['servodrift binary', bin, 'build it or set SERVODRIFT_BIN'],
    ['web/dist/index.html', join(webRoot, 'index.html'), 'run `npm ci && npm run build` in web/'],
    ['chromium', chromiumPath, 'apt-get install chromium, or set CHROMIUM'],
    ['playwright-core', playwrightPackage, 'run `npm ci` in web/'],
  ]);
  check(!absent, `setup: ${absent}`);
  const chromium = loadChromium();
  tmp = makeTmp('servodrift-dash-bench-');
  process.env.SERVODRIFT_ADMIN_TOKEN = adminToken;
  const out = { machine: { ncpu: cpus().length, loadavg_start: loadavg() } };
  log(`load average at start: ${out.machine.loadavg_start} (${out.machine.ncpu} cores)`);

  ({ base, ingest } = await startServer(join(tmp, 'bench.db')));
  const big = await createRun('BENCH-T1', 'BENCH-10HZ');
  const liveRun = await createRun('BENCH-T2', 'BENCH-LIVE');

  // 3 days at 10 Hz
  let csv = cachedCsv;
  const setup = {};
  if (!existsSync(csv)) {
    csv = join(tmp, 'paper-3d-10hz.csv');
    const t0 = Date.now();
    await runOk(['simulate', '--preset', 'paper', '--days', '3', '--rate-hz', '10', '--out', csv], 'simulate');
    setup.simulate_s = (Date.now() - t0) / 1000;
    log(`simulated ${csv} in ${setup.simulate_s.toFixed(1)} s`);
  }
  setup.csv = csv;
  let t0 = Date.now();
  await runOk(['feed', '--server', ingest, '--run', String(big.id), '--token', big.ingest_token, '--quiet', csv], 'feed');
  setup.feed_s = (Date.now() - t0) / 1000;
  const fed = await api(`api/v1/runs/${big.id}`);
  check(fed.samples === BIG_SAMPLES, `run #${big.id}: ${fed.samples} samples stored, expected ${BIG_SAMPLES}`);
  setup.samples = fed.samples;
  setup.feed_samples_per_s = fed.samples / setup.feed_s;
  log(`fed ${fed.samples} samples in ${setup.feed_s.toFixed(2)} s (${(setup.feed_samples_per_s / 1e6).toFixed(2)} M/s)`);
  t0 = Date.now();
  const fitted = await waitFor('the scheduled campaign fit', async () => {
    const r = await api(`api/v1/runs/${big.id}`);
    if (r.latest_fit && r.latest_fit.status && r.latest_fit.status !== 'ok') throw new CheckError(`scheduled fit status ${r.latest_fit.status}`);
    return r.latest_fit && r.verdict ? r : null;
  }, { timeoutMs: fitTimeoutS * 1000, intervalMs: 100 });
  setup.fit_wait_s = (Date.now() - t0) / 1000;
  setup.fit = { id: fitted.latest_fit.id, method: fitted.latest_fit.method, verdict: fitted.verdict };
  log(`scheduled fit #${fitted.latest_fit.id} (${fitted.latest_fit.method}) stored ${setup.fit_wait_s.toFixed(2)} s after the feed: verdict ${fitted.verdict}`);
  out.setup = setup;

  // browser
  const browser = await launchBrowser(chromium);
  const context = await browser.newContext({ viewport: { width: 1400, height: 1000 } });
  const watch = (page) => {
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console error on ${page.url()}: ${m.text()}`); });
    page.on('pageerror', (e) => problems.push(`uncaught exception on ${page.url()}: ${e.message}`));
  };
  const openPage = async (expected) => {
    const pg = await context.newPage();
    watch(pg);
    pg.setDefaultTimeout(20000);
    await pg.addInitScript(pageInstrumentation, expected);
    const session = await context.newCDPSession(pg);
    await session.send('Network.enable');
    await session.send('Performance.enable');
    return { page: pg, cdp: session, net: netTracker(session) };
  };
  let { page, cdp, net } = await openPage(BIG_PLOTS);

  // big run page: cold, warm
  const bigUrl = `${base}#/runs/${big.id}`;
  const cold = await loadPage(page, cdp, net, bigUrl, BIG_PLOTS);
  log(`big run cold: ready ${cold.ready_ms.toFixed(0)} ms, all plots ${cold.all_plots_ms.toFixed(0)} ms, API ${cold.net.api_bytes} B`);
  const warm = await loadPage(page, cdp, net, bigUrl, BIG_PLOTS, { reload: true });
  log(`big run warm: ready ${warm.ready_ms.toFixed(0)} ms, all plots ${warm.all_plots_ms.toFixed(0)} ms, API ${warm.net.api_bytes} B`);
  await pageErrors(page, 'big run page');
  const idle = await frames(page, IDLE_MS);
  log(`big run idle ${IDLE_MS / 1000} s: ${idle.fps.toFixed(1)} fps, p95 ${idle.frame_p95_ms?.toFixed(1)} ms, ${idle.long_tasks} long tasks`);

  // zooming
  net.reset();
  await page.evaluate(() => window.__bench.startFrames());
  const zooms = [];
  for (let i = 0; i < ZOOMS; i += 1) {
    const z = await zoomOnce(page);
    zooms.push(z);
    log(`  zoom ${i + 1}: data ${z.data_ms.toFixed(0)} ms, drawn ${z.drawn_ms.toFixed(0)} ms, ${z.points} points of ${z.source_samples} samples${z.decimated ? ' (decimated)' : ' (full detail)'}`);
    await sleep(300);
  }
  const zoomFrames = await page.evaluate(() => window.__bench.stopFrames());
  const zoomNet = net.summary();
  await pageErrors(page, 'big run page (zoom)');
  const bigHeapAfter = await heap(cdp);
  out.big_run = { id: big.id, samples: fed.samples, cold, warm, idle, zoom: { zooms, frames: zoomFrames, api_bytes: zoomNet.api_bytes }, heap_after_zoom: bigHeapAfter };

  // live run: 10 Hz × 60, data in the past (now − 3 days)
  const start = Math.floor(Date.now() / 1000) - 3 * 86400;
  const sim = run(['simulate', '--live', '--days', '1', '--rate-hz', '10', '--speed', String(LIVE_SPEED), '--start', String(start),
    '--server', ingest, '--run', String(liveRun.id), '--token', liveRun.ingest_token, '--quiet'], { name: 'live simulate' });
  await waitFor('the live run to have samples', async () => {
    if (sim.exitCode !== null) throw new CheckError(`live simulate exited ${sim.exitCode}: ${sim.stderrText().slice(-400)}`);
    return (await api(`api/v1/runs/${liveRun.id}`)).samples > 0;
  }, { timeoutMs: 20000 });
  // a new tab (the big run's is closed), so that the timings count from its navigation
  await page.close();
  ({ page, cdp, net } = await openPage(LIVE_PLOTS));
  const liveUrl = `${base}#/runs/${liveRun.id}`;
  await page.goto(liveUrl, { waitUntil: 'commit' });
  await waitFor('the live page ready with its plots and the stream open', () => page.evaluate((plots) => {
    const d = window.__dashboard;
    return d && d.ready && d.live && d.live.state === 'open' && plots.every((n) => d.plots[n] && d.plots[n].points > 0);
  }, LIVE_PLOTS), { timeoutMs: 30000, intervalMs: 50 });
  const liveLoad = await page.evaluate(() => ({ ready_ms: window.__bench.readyAt, all_plots_ms: window.__bench.plotsAt }));
  const heapBefore = await heap(cdp);
  const a = await page.evaluate(() => ({ ...window.__dashboard.live }));
  const serverA = await api(`api/v1/runs/${liveRun.id}`);
  await page.evaluate(() => window.__bench.startFrames());
  const heapSeries = [];
  for (let i = 0; i < 3; i += 1) {
    await sleep(LIVE_MS / 3);
    heapSeries.push(Number((await heap(cdp, { gc: false })).used_mb.toFixed(2)));
  }
  const liveFrames = await page.evaluate(() => window.__bench.stopFrames());
  const b = await page.evaluate(() => ({ ...window.__dashboard.live }));
  const serverB = await api(`api/v1/runs/${liveRun.id}`);
  const heapAfter = await heap(cdp);
  const livePoints = await plotPoints(page);
  const liveNet = net.summary();
  await pageErrors(page, 'live run page');
  await stop(sim);
  for (const n of LIVE_PLOTS) check(livePoints[n] > 0, `live page: plot ${n} is empty`);
  check(b.pushedPoints > a.pushedPoints, `live page: no pushed points in ${LIVE_MS / 1000} s (${a.pushedPoints} → ${b.pushedPoints})`);
  out.live_run = {
    id: liveRun.id,
    rate_samples_per_s: 10 * LIVE_SPEED,
    load: liveLoad,
    frames: liveFrames,
    server_samples_during: serverB.samples - serverA.samples,
    pushed_points: b.pushedPoints - a.pushedPoints,
    events: b.events - a.events,
    refetches: b.refetches - a.refetches,
    points_shown: b.points,
    data_advanced_s: b.lastT - a.lastT,
    lag_behind_server_s: serverB.last_t - b.lastT,
    plot_points: livePoints,
    heap_before: heapBefore,
    heap_after: heapAfter,
    heap_used_mb_during_no_gc: heapSeries,
    net: liveNet,
  };
  log(`live ${LIVE_MS / 1000} s: ${liveFrames.fps.toFixed(1)} fps, p95 ${liveFrames.frame_p95_ms?.toFixed(1)} ms, ${out.live_run.pushed_points} points pushed in ${out.live_run.events} events`);
  out.machine.loadavg_end = loadavg();
  out.problems = problems.slice();
  return out;
}

// ---- report ---------------------------------------------------------------------------------
const f = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v) ? '—' : Number(v).toFixed(d));
const kb = (b) => `${(b / 1024).toFixed(1)} KiB`;

function report(o) {
  const rows = [];
  const row = (k, v) => rows.push([k, v]);
  const s = o.setup;
  const br = o.big_run;
  const lr = o.live_run;
  row('load average (start → end)', `${o.machine.loadavg_start} → ${o.machine.loadavg_end} (${o.machine.ncpu} cores)`);
  row('record', `${s.samples.toLocaleString('en')} samples (3 d × 10 Hz) from ${s.csv}`);
  if (s.simulate_s !== undefined) row('simulate the record', `${f(s.simulate_s, 2)} s`);
  row('feed (TCP ingest)', `${f(s.feed_s, 2)} s, ${f(s.feed_samples_per_s / 1e6, 2)} M samples/s`);
  row('scheduled fit stored after feed', `${f(s.fit_wait_s, 2)} s (fit #${s.fit.id}, ${s.fit.method}, verdict ${s.fit.verdict})`);
  for (const [name, l] of [['cold', br.cold], ['warm', br.warm]]) {
    row(`big run page ${name}: ready / all plots`, `${f(l.ready_ms, 0)} ms / ${f(l.all_plots_ms, 0)} ms`);
    row(`big run page ${name}: bytes`, `API ${kb(l.net.api_bytes)} in ${l.net.api_requests} requests, static ${kb(l.net.static_bytes)}, live stream ${kb(l.net.live_stream_bytes)}`);
    row(`big run page ${name}: JS heap (after GC)`, `${f(l.heap.used_mb, 2)} MiB used of ${f(l.heap.total_mb, 2)} MiB`);
  }
  row('big run page: points per plot', Object.entries(br.warm.points).map(([k, v]) => `${k} ${v}`).join(', '));
  row('API bytes by route (cold)', Object.entries(br.cold.net.api_by_route).map(([k, v]) => `${k} ${kb(v)}`).join(', '));
  const fr = (x) => `${x.frames} frames in ${f(x.duration_ms / 1000, 1)} s (${f(x.fps, 1)} fps), interval p50 ${f(x.frame_p50_ms)} / p95 ${f(x.frame_p95_ms)} / max ${f(x.frame_max_ms)} ms, >50 ms: ${x.frames_over_50ms}; long tasks ${x.long_tasks} (max ${f(x.long_task_max_ms, 0)} ms, total ${f(x.long_task_total_ms, 0)} ms, by third ${x.long_task_ms_by_third.join('/')} ms)`;
  row('big run idle frames', fr(br.idle));
  row('big run zooming frames', fr(br.zoom.frames));
  br.zoom.zooms.forEach((z, i) => row(`  zoom ${i + 1}`, `data ${f(z.data_ms, 0)} ms, drawn ${f(z.drawn_ms, 0)} ms; ${z.points} points of ${z.source_samples.toLocaleString('en')} samples${z.decimated ? ' (decimated)' : ' (full detail)'}`));
  row('zoom API bytes (5 zooms)', kb(br.zoom.api_bytes));
  row('big run JS heap after zooms (GC)', `${f(br.heap_after_zoom.used_mb, 2)} MiB`);
  row('live run page: ready / all plots', `${f(lr.load.ready_ms, 0)} ms / ${f(lr.load.all_plots_ms, 0)} ms`);
  row(`live run ${LIVE_MS / 1000} s frames`, fr(lr.frames));
  row('live run: samples in / pushed / events', `server stored ${lr.server_samples_during}, page got ${lr.pushed_points} points in ${lr.events} events, ${lr.refetches} re-fetches; shown ${lr.points_shown}; data advanced ${f(lr.data_advanced_s, 0)} s; page behind server ${f(lr.lag_behind_server_s, 1)} s`);
  row('live run: JS heap before → after (GC)', `${f(lr.heap_before.used_mb, 2)} → ${f(lr.heap_after.used_mb, 2)} MiB (no-GC samples during: ${lr.heap_used_mb_during_no_gc.join(', ')} MiB)`);
  row('live run: bytes', `API ${kb(lr.net.api_bytes)}, live stream ${kb(lr.net.live_stream_bytes)}`);
  const w = Math.max(...rows.map((r) => r[0].length));
  process.stdout.write(`\ndashboard benchmark\n${'-'.repeat(w + 60)}\n`);
  for (const [k, v] of rows) process.stdout.write(`${k.padEnd(w)}  ${v}\n`);
  process.stdout.write(`${'-'.repeat(w + 60)}\n`);
}

let ok = false;
let result = null;
try {
  result = await main();
  ok = problems.length === 0;
} catch (err) {
  log(`FAIL: ${err instanceof CheckError ? err.message : err.stack || err}`);
} finally {
  await cleanup();
  clearTimeout(watchdog);
}
if (result) {
  report(result);
  mkdirSync(outDir, { recursive: true });
  writeFileSync(join(outDir, 'dashboard.json'), `${JSON.stringify({ ...result, ok, problems }, null, 1)}\n`);
  log(`wrote ${join(outDir, 'dashboard.json')}`);
}
for (const p of problems) log(`PROBLEM ${p}`);
process.stdout.write(`dashboard_bench: ${ok ? 'ok' : 'FAILED'}\n`);
process.exit(ok ? 0 : 1);
