// The run's event stream (GET api/v1/runs/ID/live, SSE, web/src/sse.js) and its state badge:
// pushed samples go to the live plots, pushed run updates to the header, holes and fits.

import { authHeaders } from '../../api.js';
import { LiveStream } from '../../sse.js';

const LABELS = {
  connecting: 'connecting…', open: '● live', retrying: 'reconnecting…', closed: 'stream closed',
  unsupported: 'no live stream on this server', unauthorized: 'live stream: token needed', idle: '',
};

/** Starts the stream at url() (called for each connection, so it resumes after the last
 *  sample). Its state goes to el.liveState and live (state, detail, connections, events);
 *  onSamples(data) / onRun(data) get each parsed `samples` / `run` event (a malformed event is
 *  skipped). Returns the LiveStream; stop() ends it. */
export function startLiveStream({ el, live, url, onSamples, onRun }) {
  let stream = null;
  function setState(state, detail = '') {
    live.state = state;
    live.detail = detail;
    live.connections = stream ? stream.connections : 0;
    el.liveState.textContent = LABELS[state] || state;
    el.liveState.dataset.liveState = state;
    el.liveState.title = detail;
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
      else if (ev.type === 'run') onRun(data);
    },
  });
  stream.start();
  return stream;
}
