// @ts-check
// Thin fetch wrapper: JSON in and out, the API's problem shape turned into an Error.

/** The API's problem+json answer as an Error (docs/dev/app.md). */
export class ApiError extends Error {
  constructor(problem) {
    super(problem.detail || problem.title || "request failed");
    this.problem = problem;
    this.status = problem.status;
  }
}

// Every request belongs to the login it was sent under. After a logout (in this tab or in
// another, or a 401 that ends the login) the answers to requests sent before it are dropped:
// their promise never settles, so no view of the ended login re-renders, shows an error toast
// on the login page or reports its 401 a second time.
let login = 0;
export function dropPending() { login += 1; }
const NEVER = () => new Promise(() => {});

/**
 * @param {string} method
 * @param {string} path
 * @param {unknown} [body] sent as JSON when given
 * @param {Record<string, string>} [headers] extra request headers (the stop capability)
 * @returns {Promise<any>} the decoded answer (null for 204)
 */
export async function api(method, path, body, headers = {}) {
  /** @type {RequestInit & {headers: Record<string, string>}} */
  const init = { method, headers: { ...headers }, credentials: "same-origin" };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const mine = login;
  let res, data;
  try {
    res = await fetch(path, init);
    const type = res.headers.get("content-type") || "";
    data = res.status === 204 ? null : type.includes("json") ? await res.json() : await res.text();
  } catch (e) {
    if (mine !== login) return NEVER();
    throw e;
  }
  if (mine !== login) return NEVER();
  if (!res.ok) {
    const problem = typeof data === "object" && data ? data : { status: res.status, detail: String(data) };
    if (res.status === 401 && !path.startsWith("/api/auth/")) {
      window.dispatchEvent(new CustomEvent("kneetune:unauthenticated"));
      if (mine !== login) return NEVER(); // the login page is shown: no toast over it
    }
    throw new ApiError(problem);
  }
  return data;
}

/** @param {any} err an ApiError, an Error or anything thrown @returns {string} */
export function describe(err) {
  if (err instanceof ApiError) {
    // the detail names the field in words (server/problems.py); its path is for programs
    const p = err.problem;
    const fix = p.fix ? ` Fix: ${p.fix}` : "";
    const detail = String(p.detail || p.title || "request failed");
    return `${detail[0].toUpperCase()}${detail.slice(1)}.${fix}`;
  }
  return String(err && err.message ? err.message : err);
}
