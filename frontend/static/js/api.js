// The REST client of every page: session cookie, CSRF header, one error shape.

let csrfToken = null;

export class ApiError extends Error {
  constructor(status, body) {
    const error = (body && body.error) || {};
    super(error.message || `request failed (${status})`);
    this.status = status;
    this.code = error.code;
    this.details = error.details;
  }
}

// A heavy report the server is too busy to start now (503 heavy_reads_busy) is asked again
// after its Retry-After, a few times, so a moment's crowd never reaches the person as an error.
const BUSY_RETRIES = 5;

async function fetchPatiently(url, init) {
  for (let attempt = 0; ; attempt += 1) {
    const response = await fetch(url, init);
    const busy = response.status === 503 && response.headers.has("Retry-After");
    if (!busy || init.method !== "GET" || attempt >= BUSY_RETRIES) return response;
    const seconds = Math.min(Number(response.headers.get("Retry-After")) || 2, 30);
    await new Promise((resolve) => setTimeout(resolve, seconds * 1000));
  }
}

export async function api(path, { method = "GET", body, headers = {} } = {}) {
  const init = { method, headers: { ...headers }, credentials: "same-origin" };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  if (method !== "GET" && csrfToken) init.headers["X-CSRF-Token"] = csrfToken;
  const response = await fetchPatiently(`/api/v1${path}`, init);
  if (response.status === 204) return null;
  const data = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, data);
  return data;
}

// Every item of a paged list, following its next_after cursors (500 per request).
export async function apiAll(path) {
  const join = path.includes("?") ? "&" : "?";
  let page = await api(`${path}${join}page_size=500`);
  const items = [...page.items];
  while (page.next_after) {
    page = await api(`${path}${join}page_size=500&after=${encodeURIComponent(page.next_after)}`);
    items.push(...page.items);
  }
  return items;
}

// Of overlapping requests for one view only the newest answer counts: `newest(fetcher)` resolves
// to fetcher()'s answer, or to STALE (an error dropped too) once a newer call has started, so a
// slow old answer never replaces what the user asked for since.
export const STALE = Symbol("stale answer");

export function newestOnly() {
  let latest = 0;
  return async (fetcher) => {
    const mine = ++latest;
    try {
      const answer = await fetcher();
      return mine === latest ? answer : STALE;
    } catch (error) {
      if (mine === latest) throw error;
      return STALE;
    }
  };
}

// The CSRF header of an unsafe request sent with fetch() directly (the tus uploads).
export function csrfHeaders() {
  return csrfToken ? { "X-CSRF-Token": csrfToken } : {};
}

export function setCsrf(token) {
  csrfToken = token;
}

// The logged-in user, or a redirect to the login page.
export async function requireUser() {
  const status = await api("/auth/status");
  if (!status.authenticated) {
    window.location.assign(`/login?next=${encodeURIComponent(location.pathname + location.search)}`);
    return new Promise(() => {});
  }
  setCsrf(status.user.csrf_token);
  return status.user;
}
