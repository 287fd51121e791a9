// The run view's requests: every API route the page reads for run `id`, with the point budgets
// the server decimates to (each decimated point is a min or a max of its bucket). All take the
// view's abort signal, so leaving the page cancels them.

import { api, apiUrl, ApiError } from '../../api.js';

export const FULL_POINTS = 4000; // decimated points for the full range
export const LIVE_EVENT_POINTS = 2000; // per pushed event, decimated by the server
export const ZOOM_POINTS = 3000;
export const SERIES_POINTS = 2000;

/** The requests of run `id`, cancelled by `signal`. Each returns the API's JSON answer and
 *  rejects with ApiError (or an AbortError once the signal fired). */
export function runData(id, signal) {
  const samples = (params) => api(`api/v1/runs/${id}/samples`, { params, signal });
  return {
    run: () => api(`api/v1/runs/${id}`, { signal }),
    /** The whole run decimated to FULL_POINTS. */
    fullRange: () => samples({ max_points: FULL_POINTS }),
    /** [min, max] (Unix s) decimated to ZOOM_POINTS: full detail for a short range. */
    zoomRange: (min, max) => samples({ from: min, to: max, max_points: ZOOM_POINTS }),
    gaps: () => api(`api/v1/runs/${id}/gaps`, { signal }),
    fits: () => api(`api/v1/runs/${id}/fits`, { signal }),
    fit: (fid) => api(`api/v1/fits/${fid}`, { signal }),
    /** The fit's series (data and nominal curve of days 2–3, residuals) as
     *  {series: {raw_series, nominal_series, residual_series}, fallback}. Without the series
     *  route (an older server, HTTP 404) the data and residuals come from the samples and
     *  residuals routes, there is no nominal curve and fallback is true. */
    async series(fid, fit) {
      try {
        return { series: await api(`api/v1/fits/${fid}/series`, { signal }), fallback: false };
      } catch (err) {
        if (!(err instanceof ApiError) || err.status !== 404) throw err;
      }
      const w = fit.windows || {};
      const from = w.fit ? w.fit.from : null;
      const to = w.eval ? w.eval.to : null;
      const [raw, res] = await Promise.all([
        samples({ from, to, max_points: SERIES_POINTS }),
        api(`api/v1/fits/${fid}/residuals`, { params: { max_points: SERIES_POINTS }, signal }),
      ]);
      return { series: { raw_series: raw, nominal_series: null, residual_series: res }, fallback: true };
    },
    notes: () => api(`api/v1/runs/${id}/notes`, { signal }),
    /** Admin actions (each rejects with ApiError, e.g. 401 without the admin token). */
    addNote: (body) => api(`api/v1/runs/${id}/notes`, { method: 'POST', body, signal }),
    deleteNote: (nid) => api(`api/v1/notes/${nid}`, { method: 'DELETE', signal }),
    /** body {status: 'finished' | 'aborted', reason?} */
    finish: (body) => api(`api/v1/runs/${id}/finish`, { method: 'POST', body, signal }),
    patch: (body) => api(`api/v1/runs/${id}`, { method: 'PATCH', body, signal }),
    archive: () => api(`api/v1/runs/${id}/archive`, { method: 'POST', signal }),
    remove: () => api(`api/v1/runs/${id}`, { method: 'DELETE', signal }),
    restore: () => api(`api/v1/runs/${id}/restore`, { method: 'POST', signal }),
    /** URL of the event stream, resuming after Unix time `after` ('' for the server's default). */
    liveUrl: (after) => apiUrl(`api/v1/runs/${id}/live`, { after, max_points: LIVE_EVENT_POINTS }),
  };
}
