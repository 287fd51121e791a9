// Unit test of the dashboard's event-stream parser (web/src/sse.js): line ends split across
// chunks, multi-line data, comments, ids, retry and the unterminated last event.
// Run: node --test tests/web/sse_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import { SseParser } from '../../web/src/sse.js';

function parseAll(chunks) {
  const events = [];
  const retries = [];
  const p = new SseParser((e) => events.push(e), (ms) => retries.push(ms));
  for (const c of chunks) p.push(c);
  p.end();
  return { events, retries, lastEventId: p.lastEventId };
}

const stream = 'retry: 2000\n\n: keep-alive\n\nevent: samples\nid: 17.5\ndata: {"t":[1,\ndata: 2]}\n\nevent: run\ndata: {"id":3}\n\n';

test('whole stream in one chunk', () => {
  const { events, retries, lastEventId } = parseAll([stream]);
  assert.deepEqual(retries, [2000]);
  assert.equal(events.length, 2);
  assert.deepEqual(events[0], { type: 'samples', data: '{"t":[1,\n2]}', id: '17.5' });
  assert.deepEqual(JSON.parse(events[0].data), { t: [1, 2] });
  assert.equal(events[1].type, 'run');
  assert.equal(events[1].id, '17.5', 'an event without id keeps the last id');
  assert.equal(lastEventId, '17.5');
});

test('every split point and CRLF / CR line ends give the same events', () => {
  const expected = parseAll([stream]).events;
  for (const eol of ['\n', '\r\n', '\r']) {
    const s = stream.replace(/\n/g, eol);
    for (let i = 0; i <= s.length; i += 1) {
      const got = parseAll([s.slice(0, i), s.slice(i)]).events;
      assert.deepEqual(got, expected, `eol ${JSON.stringify(eol)} split at ${i}`);
    }
    const bytewise = parseAll(s.split('')).events;
    assert.deepEqual(bytewise, expected, `eol ${JSON.stringify(eol)} one character at a time`);
  }
});

test('an event not ended by a blank line is dropped; fields without colon, BOM, bad retry', () => {
  const { events, retries } = parseAll(['\ufeffdata\n\nretry: 12x\ndata: a\ndata:b\n\ndata: lost']);
  assert.deepEqual(events.map((e) => e.data), ['', 'a\nb']);
  assert.deepEqual(retries, []);
});

test('id with NUL is ignored, empty id resets', () => {
  const { events } = parseAll(['id: 5\ndata: x\n\nid: a\0b\ndata: y\n\nid\ndata: z\n\n']);
  assert.deepEqual(events.map((e) => e.id), ['5', '5', '']);
});

// ---- LiveStream against a scripted fetch --------------------------------------------------
import { LiveStream } from '../../web/src/sse.js';

function sseResponse(chunks, { status = 200, type = 'text/event-stream' } = {}) {
  const enc = new TextEncoder();
  const body = new ReadableStream({
    start(c) {
      for (const ch of chunks) c.enqueue(enc.encode(ch));
      c.close();
    },
  });
  return new Response(body, { status, headers: { 'content-type': type } });
}

test('reconnects after the stream ends, resending the last event id; stops on 404', async () => {
  const calls = [];
  const script = [
    () => sseResponse(['retry: 10\n\nevent: samples\nid: 1', '00\ndata: {"t":[100]}\n\n']),
    () => { throw new TypeError('network down'); },
    () => sseResponse(['event: samples\nid: 200\ndata: {"t":[200]}\n\n', ': keep-alive\n\n']),
    () => new Response('{"error":{}}', { status: 404, headers: { 'content-type': 'application/json' } }),
  ];
  const events = [];
  const states = [];
  await new Promise((resolve, reject) => {
    const s = new LiveStream({
      url: () => `http://x/live?n=${calls.length}`,
      headers: () => ({ Authorization: 'Bearer tok' }),
      fetchImpl: async (url, init) => {
        calls.push({ url, headers: { ...init.headers } });
        const next = script.shift();
        if (!next) { reject(new Error('too many connections')); return new Promise(() => {}); }
        return next();
      },
      onEvent: (e) => events.push(e),
      onState: (st) => {
        states.push(st);
        if (st === 'unsupported') resolve();
      },
    });
    s.start();
    setTimeout(() => { s.stop(); reject(new Error(`timeout; states ${states}`)); }, 5000);
  });
  assert.deepEqual(events.map((e) => [e.type, e.id, JSON.parse(e.data).t[0]]), [['samples', '100', 100], ['samples', '200', 200]]);
  assert.equal(calls.length, 4);
  assert.equal(calls[0].headers['Last-Event-ID'], undefined);
  assert.equal(calls[1].headers['Last-Event-ID'], '100');
  assert.equal(calls[2].headers['Last-Event-ID'], '100', 'a failed connection keeps the id');
  assert.equal(calls[3].headers['Last-Event-ID'], '200');
  assert.ok(calls.every((c) => c.headers.Authorization === 'Bearer tok' && c.headers.Accept === 'text/event-stream'));
  assert.deepEqual(states.filter((s) => s !== 'connecting'), ['open', 'retrying', 'retrying', 'open', 'retrying', 'unsupported']);
});

test('a 401 stops with "unauthorized"; a wrong content type is retried', async () => {
  const script = [
    () => sseResponse(['<html>'], { type: 'text/html' }),
    () => new Response('', { status: 401 }),
  ];
  const states = [];
  await new Promise((resolve, reject) => {
    const s = new LiveStream({
      url: () => 'http://x/live',
      fetchImpl: async () => script.shift()(),
      onEvent: () => reject(new Error('no event expected')),
      onState: (st) => { states.push(st); if (st === 'unauthorized') resolve(); },
    });
    s.retryMs = 10;
    s.start();
    setTimeout(() => { s.stop(); reject(new Error(`timeout; states ${states}`)); }, 5000);
  });
  assert.deepEqual(states.filter((s) => s !== 'connecting'), ['retrying', 'unauthorized']);
});
