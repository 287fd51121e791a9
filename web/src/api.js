// The JSON API client. URLs are relative to the page (`api/v1/...`), so the dashboard works
// behind a reverse proxy under a sub-path. The optional token (read or admin) lives in
// localStorage and goes out as `Authorization: Bearer`.

const TOKEN_KEY = 'servodrift.token';
const TIMEOUT_MS = 20000;

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || '';
  } catch {
    return '';
  }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    // storage disabled: the token lasts for this page only
  }
}

export function authHeaders() {
  const t = getToken();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

/** An HTTP or API error: status (0 for a network error), code and message from the server's
 *  `{"error": {"code", "message"}}` body when it sent one. */
export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

/** URL of an API path (relative to the page), with query parameters; null/'' values dropped. */
export function apiUrl(path, params = {}) {
  const url = new URL(path, document.baseURI);
  for (const [k, v] of Object.entries(params)) {
    if (v !== null && v !== undefined && v !== '') url.searchParams.set(k, String(v));
  }
  return url.toString();
}

/** GET (or another method with a JSON body) and parse JSON. Rejects with ApiError. */
export async function api(path, { params = {}, method = 'GET', body, signal } = {}) {
  const controller = new AbortController();
  const timer = setTimeout(() => controller.abort(), TIMEOUT_MS);
  const onAbort = () => controller.abort();
  if (signal) {
    if (signal.aborted) controller.abort();
    else signal.addEventListener('abort', onAbort, { once: true });
  }
  let res;
  try {
    const headers = { Accept: 'application/json', ...authHeaders() };
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    res = await fetch(apiUrl(path, params), {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      signal: controller.signal,
      cache: 'no-store',
    });
  } catch (err) {
    if (signal && signal.aborted) throw err;
    throw new ApiError(0, 'network', controller.signal.aborted ? 'request timed out' : `network error: ${err.message}`);
  } finally {
    clearTimeout(timer);
    if (signal) signal.removeEventListener('abort', onAbort);
  }
  const text = await res.text();
  let json = null;
  try {
    json = text ? JSON.parse(text) : null;
  } catch {
    json = null;
  }
  if (!res.ok) {
    const e = json && json.error ? json.error : {};
    throw new ApiError(res.status, e.code || `http_${res.status}`, e.message || `HTTP ${res.status} ${res.statusText}`);
  }
  if (json === null) throw new ApiError(res.status, 'bad_json', `${path}: the answer is not JSON`);
  return json;
}

export function isAbort(err) {
  return err && (err.name === 'AbortError' || (err instanceof DOMException && err.name === 'AbortError'));
}
