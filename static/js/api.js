// The HTTP contract of /work/shared/API.md, and nothing else: every call the page makes to
// the server goes through this module.

const BASE = "/api/v1";

/** An error answer (problem+json): `status`, `title`, `detail`, `errors: [{field, message}]`. */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.title = problem.title || `HTTP ${status}`;
    this.errors = Array.isArray(problem.errors) ? problem.errors : [];
  }
}

async function request(method, path, body) {
  const init = { method, headers: { Accept: "application/json" } };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(BASE + path, init);
  if (response.status === 204) return null;
  const text = await response.text();
  let parsed = null;
  try {
    parsed = text ? JSON.parse(text) : null;
  } catch {
    parsed = { detail: text.slice(0, 200) };
  }
  if (!response.ok) throw new ApiError(response.status, parsed || {});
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

export const presets = once(() => request("GET", "/presets"));

/** The trace channels `[{name, unit}]` in MODEL.md §7 order, `time_s` first. */
export const channels = once(() => request("GET", "/channels"));

/**
 * The text limits the server enforces, as its OpenAPI document states them: characters of a
 * job's label and of an archived scenario's name, description and author; its number of tags.
 */
export const limits = once(async () => {
  const { SubmitJob, ScenarioBody } = (await request("GET", "/openapi.json")).components.schemas;
  const scenario = ScenarioBody.properties;
  return {
    labelChars: SubmitJob.properties.label.maxLength,
    nameChars: scenario.name.maxLength,
    descriptionChars: scenario.description.maxLength,
    authorChars: scenario.author.maxLength,
    tagsCount: scenario.tags.maxItems,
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
/** `body` = `{name, description?, tags?, author?, scenario}`; PUT answers `changed: false` for a no-op. */
export const createScenario = (body) => request("POST", "/scenarios", body);
export const updateScenario = (id, body) => request("PUT", `/scenarios/${encodeURIComponent(id)}`, body);
export const deleteScenario = (id) => request("DELETE", `/scenarios/${encodeURIComponent(id)}`);
export const scenarioVersions = (id) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions`);
export const scenarioVersion = (id, n) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions/${n}`);
export const versionDiff = (id, a, b) => request("GET", `/scenarios/${encodeURIComponent(id)}/versions/${a}/diff/${b}`);
export const jobsDiff = (a, b) => request("GET", "/scenarios/diff" + query({ a_job: a, b_job: b }));
export const scenarioExportUrl = (id) => `${BASE}/scenarios/${encodeURIComponent(id)}/export`;
export const importScenario = (file, rename) => request("POST", "/scenarios/import" + query({ rename }), file);

export const isTerminal = (status) => status === "succeeded" || status === "failed" || status === "cancelled";
