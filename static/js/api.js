// The HTTP contract of /work/shared/API.md, and nothing else: every call the page makes to
// the server goes through this module.

const BASE = "/api/v1";

/**
 * An error answer (problem+json): `status`, `title`, `detail`, `errors: [{field, message}]`,
 * and for a 429 `retryAfter` (seconds, from the Retry-After header) when the server gave one.
 */
export class ApiError extends Error {
  constructor(status, problem, retryAfter = null) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.title = problem.title || `HTTP ${status}`;
    this.errors = Array.isArray(problem.errors) ? problem.errors : [];
    this.retryAfter = retryAfter;
  }
}

const MUTATING = new Set(["POST", "PUT", "PATCH", "DELETE"]);

/** The session's CSRF token (ACCESS.md): from `me()` or `login()`, sent on every mutating request. */
let csrfToken = null;
/** Who hears of a 401 (no principal): main.js sends the user to the login screen. */
let unauthorized = () => {};

/** `fn(error)` whenever an API answer is 401, except the login's own. */
export function onUnauthorized(fn) {
  unauthorized = fn;
}

async function request(method, path, body, { quiet401 = false } = {}) {
  const init = { method, headers: { Accept: "application/json" }, credentials: "same-origin" };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  if (MUTATING.has(method) && csrfToken) init.headers["X-CSRF-Token"] = csrfToken;
  const response = await fetch(BASE + path, init);
  if (response.status === 204) return null;
  const text = await response.text();
  let parsed = null;
  try {
    parsed = text ? JSON.parse(text) : null;
  } catch {
    parsed = { detail: text.slice(0, 200) };
  }
  if (!response.ok) {
    const retry = Number.parseInt(response.headers.get("Retry-After") ?? "", 10);
    const error = new ApiError(response.status, parsed || {}, Number.isFinite(retry) ? retry : null);
    if (response.status === 401 && !quiet401) {
      csrfToken = null;
      unauthorized(error);
    }
    throw error;
  }
  return parsed;
}

function query(params) {
  const entries = Object.entries(params).filter(([, v]) => v !== undefined && v !== null && v !== "");
  return entries.length ? "?" + new URLSearchParams(entries).toString() : "";
}

/** `fetcher()` once per page: later calls share its answer; a failure is forgotten, so the next call asks again. */
function once(fetcher) {
  let promise = null;
  return () =>
    (promise ??= fetcher().catch((e) => {
      promise = null;
      throw e;
    }));
}

/** Who is calling: `{user, role, auth: "session"|"token"|"none", csrf_token}`; a 401 when nobody is signed in. */
export async function me() {
  const who = await request("GET", "/me", undefined, { quiet401: true });
  csrfToken = who.csrf_token || null;
  return who;
}

/** Sign in with a password: `{user, role, csrf_token, auth}`; 401 wrong user or password, 429 too many attempts. */
export async function login(user, password) {
  const who = await request("POST", "/login", { user, password }, { quiet401: true });
  csrfToken = who.csrf_token || null;
  return who;
}

export async function logout() {
  try {
    await request("POST", "/logout", undefined, { quiet401: true });
  } finally {
    csrfToken = null;
  }
}

/** The caller's API tokens (admins may name another `user`). */
export const listTokens = (user) => request("GET", "/tokens" + query({ user }));
/** `{name, expires_in_days?}` → the token with its secret in `token`, shown only this once. */
export const createToken = (body) => request("POST", "/tokens", body);
export const revokeToken = (id) => request("DELETE", `/tokens/${encodeURIComponent(id)}`);

export const listUsers = () => request("GET", "/users");
/** `{name, role, password?}`. */
export const createUser = (body) => request("POST", "/users", body);
/** `{role?, password?}`. */
export const updateUser = (name, body) => request("PATCH", `/users/${encodeURIComponent(name)}`, body);
export const deleteUser = (name) => request("DELETE", `/users/${encodeURIComponent(name)}`);

export const presets = once(() => request("GET", "/presets"));
/** `[{name, margin_unit, description}]`: the verdicts every run is judged by. */
export const verdicts = once(() => request("GET", "/verdicts"));

/** The trace channels `[{name, unit}]` in MODEL.md §7 order, `time_s` first. */
export const channels = once(() => request("GET", "/channels"));

/**
 * The text limits the server enforces, as its OpenAPI document states them: characters of a
 * job's label and of an archived scenario's name and description; its number of tags. A limit
 * the document does not state is undefined (and the page sets none).
 */
export const limits = once(async () => {
  const { SubmitJob, ScenarioBody } = (await request("GET", "/openapi.json")).components.schemas;
  const job = SubmitJob?.properties ?? {};
  const scenario = ScenarioBody?.properties ?? {};
  return {
    labelChars: job.label?.maxLength,
    nameChars: scenario.name?.maxLength,
    descriptionChars: scenario.description?.maxLength,
    tagsCount: scenario.tags?.maxItems,
  };
});

/** `submission` = `{scenario, analysis?, label?}` or `{scenario_id, version?, analysis?, label?}`. */
export const submitJob = (submission) => request("POST", "/jobs", submission);
export const listJobs = (params = {}) => request("GET", "/jobs" + query(params));
export const getJob = (id) => request("GET", `/jobs/${encodeURIComponent(id)}`);
export const cancelJob = (id) => request("POST", `/jobs/${encodeURIComponent(id)}/cancel`);
export const deleteJob = (id) => request("DELETE", `/jobs/${encodeURIComponent(id)}`);
export const characteristic = (id) => request("GET", `/jobs/${encodeURIComponent(id)}/characteristic`);

/** Columnar trace; `opts` = `{channels: [...], from_s, to_s, max_points}`. */
export function trace(id, opts = {}) {
  const params = {
    channels: opts.channels ? opts.channels.join(",") : undefined,
    from_s: opts.from_s,
    to_s: opts.to_s,
    max_points: opts.max_points,
  };
  return request("GET", `/jobs/${encodeURIComponent(id)}/trace` + query(params));
}

export const traceCsvUrl = (id) => `${BASE}/jobs/${encodeURIComponent(id)}/trace.csv`;

export function jobEvents(id) {
  return new EventSource(`${BASE}/jobs/${encodeURIComponent(id)}/events`);
}

export const listScenarios = (params = {}) => request("GET", "/scenarios" + query(params));
export const getScenario = (id) => request("GET", `/scenarios/${encodeURIComponent(id)}`);
/** `body` = `{name, description?, tags?, scenario}` (the server records the author); PUT answers `changed: false` for a no-op. */
export const createScenario = (body) => request("POST", "/scenarios", body);
export const updateScenario = (id, body) => request("PUT", `/scenarios/${encodeURIComponent(id)}`, body);
export const deleteScenario = (id) => request("DELETE", `/scenarios/${encodeURIComponent(id)}`);
export const scenarioVersions = (id) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions`);
export const scenarioVersion = (id, n) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions/${n}`);
export const versionDiff = (id, a, b) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions/${a}/diff/${b}`);
export const jobsDiff = (a, b) => request("GET", "/scenarios/diff" + query({ a_job: a, b_job: b }));
export const scenarioExportUrl = (id) => `${BASE}/scenarios/${encodeURIComponent(id)}/export`;
/** `{visibility: "team"|"private", grants: [{user, level: "read"|"edit"|"manage"}]}` → the same, as stored. */
export const setScenarioAccess = (id, access) => request("PUT", `/scenarios/${encodeURIComponent(id)}/access`, access);
export const importScenario = (file, rename) => request("POST", "/scenarios/import" + query({ rename }), file);

/**
 * A recording read and decimated as a job would read it, for the editor to plot:
 * `{quantity: "n2"|"load", recording: spec, n2_rated_rpm?}` → `{breakpoints, source, samples}`;
 * a 422 lists each problem of the file by row and column.
 */
export const previewRecording = (body) => request("POST", "/recordings/preview", body);

export const isTerminal = (status) => status === "succeeded" || status === "failed" || status === "cancelled";

/** A study definition (API.md "Studies") → its summary; 422 names every bad field, members by index. */
export const createStudy = (definition) => request("POST", "/studies", definition);
export const listStudies = (params = {}) => request("GET", "/studies" + query(params));
export const getStudy = (id) => request("GET", `/studies/${encodeURIComponent(id)}`);
export const cancelStudy = (id) => request("POST", `/studies/${encodeURIComponent(id)}/cancel`);
export const deleteStudy = (id) => request("DELETE", `/studies/${encodeURIComponent(id)}`);
/** A page of members; `params` = `{sort, status, verdict, limit, cursor}`. */
export const studyMembers = (id, params = {}) => request("GET", `/studies/${encodeURIComponent(id)}/members` + query(params));
export const studyMembersCsvUrl = (id) => `${BASE}/studies/${encodeURIComponent(id)}/members.csv`;
/** Re-run a finished member with its trace kept: the new job. */
export const rerunMember = (id, index) => request("POST", `/studies/${encodeURIComponent(id)}/members/${index}/rerun`);

/** `progress` events while the study runs, one `status` event when it ends. */
export function studyEvents(id) {
  return new EventSource(`${BASE}/studies/${encodeURIComponent(id)}/events`);
}
