// The run's event stream (GET api/v1/runs/ID/live, SSE, web/src/sse.js) and its state badge:
// pushed samples go to the live plots, pushed run updates to the header, holes and fits.

import { authHeaders } from '../../api.js';
import { LiveStream } from '../../sse.js';
import { liveLabel } from './prepare.js';

const RELABEL_MS = 5000; // the stalled badge's age advances without events

const LABELS = {
  connecting: 'connecting…', open: '● live', retrying: 'reconnecting…', closed: 'stream closed',
  unsupported: 'no live stream on this server', unauthorized: 'live stream: token needed', idle: '',
};

/** Starts the stream at url() (called for each connection, so it resumes after the last
 *  sample). Its state goes to el.liveState and live (state, detail, connections, events;
 *  live.stream the badge state: live, stalled, idle, finished or the connection's); while
 *  connected the badge is the run's stream (getRun().stream: '● live' only while data arrive,
 *  "stalled since …" when they stopped, none for a finished run). onSamples(data) / onRun(data)
 *  get each parsed `samples` / `run` event (a malformed event is skipped). Returns the
 *  LiveStream; stop() ends it. */
export function startLiveStream({ el, live, url, onSamples, onRun, getRun = () => null }) {
  let stream = null;
  function relabel() {
    const r = getRun();
    const label = liveLabel(live.state, LABELS[live.state] ?? live.state, r && r.stream, Date.now() / 1000);
    live.stream = label.state;
    el.liveState.textContent = label.text;
    el.liveState.dataset.liveState = label.state;
  }
  function setState(state, detail = '') {
    live.state = state;
    live.detail = detail;
    live.connections = stream ? stream.connections : 0;
    el.liveState.title = detail;
    relabel();
  }
  stream = new LiveStream({
    url,
    headers: authHeaders,
    onState: setState,
    onEvent: (ev) => {
      let data;
      try {
        data = JSON.parse(ev.data);
      } catch {
        return; // a malformed event is skipped, the stream goes on
      }
      live.events += 1;
      if (ev.type === 'samples') onSamples(data);
      else if (ev.type === 'run') {
        onRun(data);
        relabel();
      }
    },
  });
  const timer = setInterval(relabel, RELABEL_MS);
  const stop = stream.stop.bind(stream);
  stream.stop = () => {
    clearInterval(timer);
    stop();
  };
  stream.start();
  return stream;
}
