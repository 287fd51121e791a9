// Server-Sent Events over fetch(): a parser for the text/event-stream format (WHATWG HTML
// §9.2.6) and a reconnecting client. fetch() rather than EventSource so that the request can
// carry an Authorization header; the client resends the last event id as Last-Event-ID after a
// reconnect, honours `retry:` and treats a silent stream (no byte, not even the server's
// keep-alive comment, for `idleTimeoutMs`) as dead.
//
// No DOM dependency: the parser is unit-tested under node (tests/web/sse_test.mjs).

/** Incremental event-stream parser. push() text chunks as they arrive (any split, CR, LF or
 *  CRLF line ends); onEvent({type, data, id}) is called for each complete event, onRetry(ms)
 *  for each valid `retry:` field. lastEventId holds the id to resume from. */
export class SseParser {
  constructor(onEvent, onRetry = () => {}) {
    this.onEvent = onEvent;
    this.onRetry = onRetry;
    this.lastEventId = '';
    this.buffer = '';
    this.skipLf = false; // the previous chunk ended in CR: a leading LF belongs to that line end
    this.type = '';
    this.data = [];
    this.hasData = false;
    this.bom = true;
  }

  push(chunk) {
    let text = chunk;
    if (this.bom) {
      if (text.length === 0) return;
      if (text.charCodeAt(0) === 0xfeff) text = text.slice(1);
      this.bom = false;
    }
    if (this.skipLf && text.startsWith('\n')) text = text.slice(1);
    this.skipLf = false;
    this.buffer += text;
    let start = 0;
    for (;;) {
      let i = start;
      const n = this.buffer.length;
      while (i < n) {
        const c = this.buffer.charCodeAt(i);
        if (c === 10 || c === 13) break;
        i += 1;
      }
      if (i >= n) break;
      const line = this.buffer.slice(start, i);
      if (this.buffer.charCodeAt(i) === 13) {
        if (i + 1 < n) {
          start = this.buffer.charCodeAt(i + 1) === 10 ? i + 2 : i + 1;
        } else {
          start = i + 1;
          this.skipLf = true;
        }
      } else {
        start = i + 1;
      }
      this.line(line);
    }
    this.buffer = this.buffer.slice(start);
  }

  /** The stream ended: an event not terminated by a blank line is discarded (per spec). */
  end() {
    this.buffer = '';
    this.type = '';
    this.data = [];
    this.hasData = false;
  }

  line(line) {
    if (line === '') {
      if (this.hasData) {
        this.onEvent({ type: this.type || 'message', data: this.data.join('\n'), id: this.lastEventId });
      }
      this.type = '';
      this.data = [];
      this.hasData = false;
      return;
    }
    if (line.startsWith(':')) return; // comment (keep-alive)
    const colon = line.indexOf(':');
    let field = line;
    let value = '';
    if (colon >= 0) {
      field = line.slice(0, colon);
      value = line.slice(colon + 1);
      if (value.startsWith(' ')) value = value.slice(1);
    }
    switch (field) {
      case 'event': this.type = value; break;
      case 'data': this.data.push(value); this.hasData = true; break;
      case 'id': if (!value.includes('\0')) this.lastEventId = value; break;
      case 'retry': if (/^\d+$/.test(value)) this.onRetry(Number(value)); break;
      default: break; // unknown fields are ignored
    }
  }
}

/** A reconnecting event stream. `url()` is called for each connection (so it can carry the
 *  newest position), `headers()` likewise. onEvent(ev) per event, onState(state, detail) on
 *  'connecting' | 'open' | 'retrying' | 'closed' | 'unsupported' (404/405: the server has no such
 *  stream) | 'unauthorized' (401/403). 4xx other than 408/429 stop the stream; network errors,
 *  5xx and a stream that ends reconnect after the server's retry delay (default 2 s, backoff up
 *  to 30 s while connections keep failing). */
export class LiveStream {
  constructor({ url, headers = () => ({}), onEvent, onState = () => {}, idleTimeoutMs = 45000,
    fetchImpl = (...a) => fetch(...a) }) {
    this.url = url;
    this.headers = headers;
    this.onEvent = onEvent;
    this.onState = onState;
    this.idleTimeoutMs = idleTimeoutMs;
    this.fetchImpl = fetchImpl;
    this.retryMs = 2000;
    this.failures = 0;
    this.lastEventId = '';
    this.stopped = false;
    this.controller = null;
    this.timer = null;
    this.connections = 0;
  }

  start() {
    this.stopped = false;
    this.connect();
    return this;
  }

  stop() {
    this.stopped = true;
    clearTimeout(this.timer);
    if (this.controller) this.controller.abort();
    this.controller = null;
  }

  async connect() {
    if (this.stopped) return;
    this.connections += 1;
    const controller = new AbortController();
    this.controller = controller;
    let idle = null;
    const touch = () => {
      clearTimeout(idle);
      idle = setTimeout(() => controller.abort(new Error('idle')), this.idleTimeoutMs);
    };
    this.onState('connecting');
    let reason = 'ended';
    try {
      const headers = { Accept: 'text/event-stream', ...this.headers() };
      if (this.lastEventId) headers['Last-Event-ID'] = this.lastEventId;
      touch();
      const res = await this.fetchImpl(this.url(), { headers, signal: controller.signal, cache: 'no-store' });
      if (res.status === 404 || res.status === 405) {
        clearTimeout(idle);
        this.stopped = true;
        this.onState('unsupported', `HTTP ${res.status}`);
        return;
      }
      if (res.status === 401 || res.status === 403) {
        clearTimeout(idle);
        this.stopped = true;
        this.onState('unauthorized', `HTTP ${res.status}`);
        return;
      }
      if (!res.ok || !res.body) {
        if (res.status >= 400 && res.status < 500 && res.status !== 408 && res.status !== 429) {
          clearTimeout(idle);
          this.stopped = true;
          this.onState('closed', `HTTP ${res.status}`);
          return;
        }
        throw new Error(`HTTP ${res.status}`);
      }
      const type = res.headers.get('content-type') || '';
      if (!type.startsWith('text/event-stream')) throw new Error(`unexpected content type ${type}`);
      this.onState('open');
      const parser = new SseParser(
        (ev) => {
          this.lastEventId = ev.id;
          this.failures = 0;
          this.onEvent(ev);
        },
        (ms) => { this.retryMs = ms; },
      );
      parser.lastEventId = this.lastEventId;
      const reader = res.body.getReader();
      const decoder = new TextDecoder();
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        touch();
        parser.push(decoder.decode(value, { stream: true }));
      }
      parser.push(decoder.decode());
      parser.end();
      this.lastEventId = parser.lastEventId;
    } catch (err) {
      if (this.stopped) return;
      reason = err && err.message ? err.message : String(err);
      this.failures += 1;
    } finally {
      clearTimeout(idle);
    }
    if (this.stopped) return;
    const delay = Math.min(30000, this.retryMs * 2 ** Math.min(this.failures > 0 ? this.failures - 1 : 0, 4));
    this.onState('retrying', `${reason}; reconnecting in ${(delay / 1000).toFixed(1)} s`);
    this.timer = setTimeout(() => this.connect(), delay);
  }
}
