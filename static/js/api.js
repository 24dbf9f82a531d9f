// Thin fetch wrapper: JSON in and out, the API's problem shape turned into an Error.

export class ApiError extends Error {
  constructor(problem) {
    super(problem.detail || problem.title || "request failed");
    this.problem = problem;
    this.status = problem.status;
  }
}

export async function api(method, path, body) {
  const init = { method, headers: {}, credentials: "same-origin" };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const res = await fetch(path, init);
  if (res.status === 204) return null;
  const type = res.headers.get("content-type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) {
    const problem = typeof data === "object" ? data : { status: res.status, detail: String(data) };
    if (res.status === 401 && !path.startsWith("/api/auth/")) {
      window.dispatchEvent(new CustomEvent("kneetune:unauthenticated"));
    }
    throw new ApiError(problem);
  }
  return data;
}

export function describe(err) {
  if (err instanceof ApiError) {
    const p = err.problem;
    const field = p.field ? ` [${p.field}]` : "";
    const fix = p.fix ? ` Fix: ${p.fix}` : "";
    return `${p.detail}${field}.${fix}`;
  }
  return String(err && err.message ? err.message : err);
}
