// The job list in the sidebar: status, live progress (SSE), run time, the estimated error,
// cancel, delete and the selection for comparison. This module owns every EventSource, so a
// job is watched once however many views show it; other views hear about changes through
// `onJobChange`.

import * as api from "./api.js";
import { formatDuration, h, jobTitle, runSeconds } from "./dom.js";
import { formatError, formatSetting } from "./metrics.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

/** At most this many streams at once: a browser allows six HTTP/1.1 connections per host. */
const MAX_STREAMS = 3;
const POLL_MS = 2000;

const jobs = new Map();
const items = new Map();
const streams = new Map();
const selected = new Set();
const pinned = new Set();
let list, emptyNote, compareButton, currentId = null, pollTimer = null;
/** Bumped by `stopJobs`, so that an answer asked for before it is dropped. */
let generation = 0;

const EVENT = "csdlab:job";

/** `fn(job, {deleted})` on every change of any job. Returns an unsubscribe function. */
export function onJobChange(fn) {
  const listener = (e) => fn(e.detail.job, e.detail);
  document.addEventListener(EVENT, listener);
  return () => document.removeEventListener(EVENT, listener);
}

function announce(job, extra = {}) {
  document.dispatchEvent(new CustomEvent(EVENT, { detail: { job, ...extra } }));
}

/** Mark the job the main view shows. */
export function setCurrent(id) {
  currentId = id;
  for (const [jid, li] of items) {
    if (jid === id) li.setAttribute("aria-current", "true");
    else li.removeAttribute("aria-current");
  }
}

export function initJobs(container, { onCompare }) {
  compareButton = h("button", { type: "button", disabled: true, onclick: () => onCompare([...selected]) }, "Compare selected");
  list = h("ul", { class: "job-list", "aria-labelledby": "jobs-title" });
  emptyNote = h("p", { class: "hint" }, "No jobs yet. Start one from “New run”.");
  container.replaceChildren(
    h(
      "div",
      { class: "jobs-head" },
      h("h2", { id: "jobs-title" }, "Jobs"),
      h("button", { type: "button", class: "small", onclick: refresh, title: "Reload the job list" }, "Refresh"),
    ),
    h("div", { class: "compare-bar" }, compareButton, h("span", { class: "hint" }, "tick two or more finished jobs")),
    list,
    emptyNote,
  );
  refresh();
}

/** Forget every job and close every stream (on sign-out, before the next user's list). */
export function stopJobs() {
  generation += 1;
  clearTimeout(pollTimer);
  pollTimer = null;
  for (const id of [...streams.keys()]) unwatch(id);
  jobs.clear();
  items.clear();
  selected.clear();
  pinned.clear();
  list?.replaceChildren();
}

/** Reload the newest jobs from the server and keep streams on the running ones. */
async function refresh() {
  const asked = generation;
  let page;
  try {
    page = await api.listJobs({ limit: 50 });
    if (asked !== generation) return;
  } catch (e) {
    if (asked !== generation) return;
    emptyNote.textContent = `Could not load jobs: ${e.message}`;
    emptyNote.hidden = false;
    return;
  }
  const seen = new Set();
  for (const job of page.items || []) {
    seen.add(job.id);
    upsert(job);
  }
  for (const id of [...jobs.keys()]) if (!seen.has(id) && !pinned.has(id)) forget(id);
  schedule();
}

/** A job the page just created or opened: show it and follow it until it ends. */
export function track(job) {
  pinned.add(job.id);
  upsert(job);
  watch(job.id);
}

function upsert(job) {
  const old = jobs.get(job.id);
  const merged = old ? { ...old, ...job } : job;
  jobs.set(job.id, merged);
  render(merged);
  if (!old || old.status !== merged.status || old.progress !== merged.progress || old.metrics !== merged.metrics) {
    announce(merged);
  }
  return merged;
}

function forget(id) {
  jobs.delete(id);
  items.get(id)?.remove();
  items.delete(id);
  selected.delete(id);
  pinned.delete(id);
  unwatch(id);
  updateCompare();
  emptyNote.hidden = jobs.size > 0;
}

/** A job that is gone from the server: drop it and tell the views showing it. */
function forgetDeleted(id) {
  forget(id);
  announce({ id }, { deleted: true });
}

/** Follow a job's events; the job the user is looking at always gets a stream. */
function watch(id) {
  const job = jobs.get(id);
  if (streams.has(id) || (job && api.isTerminal(job.status))) return;
  if (streams.size >= MAX_STREAMS && id !== currentId) return;
  const source = api.jobEvents(id);
  streams.set(id, source);
  const onData = (e) => {
    let data;
    try {
      data = JSON.parse(e.data);
    } catch {
      return;
    }
    const update = { id };
    if (typeof data === "number") update.progress = data;
    if (data && typeof data === "object") {
      if (Number.isFinite(data.progress)) update.progress = data.progress;
      if (typeof data.status === "string") update.status = data.status;
    }
    // An ended job is announced once, whole (with its metrics), after `finish` fetches it.
    if (api.isTerminal(update.status)) finish(id);
    else upsert(update);
  };
  source.addEventListener("progress", onData);
  source.addEventListener("status", onData);
  // The server ends the stream when the job ends; reconnecting is then pointless.
  source.addEventListener("error", () => finish(id));
}

function unwatch(id) {
  streams.get(id)?.close();
  streams.delete(id);
}

async function finish(id) {
  unwatch(id);
  const asked = generation;
  try {
    const job = await api.getJob(id);
    if (asked !== generation) return;
    upsert(job);
  } catch (e) {
    if (asked !== generation) return;
    if (e instanceof api.ApiError && e.status === 404) {
      forgetDeleted(id);
    }
  }
  schedule();
}

/** Poll while some job is active and not streamed; start streams as slots free up. */
function schedule() {
  const active = [...jobs.values()].filter((j) => !api.isTerminal(j.status));
  for (const j of active) watch(j.id);
  const unstreamed = active.some((j) => !streams.has(j.id));
  clearTimeout(pollTimer);
  pollTimer = null;
  if (unstreamed) pollTimer = setTimeout(refresh, POLL_MS);
}

function updateCompare() {
  compareButton.disabled = selected.size < 2;
  compareButton.textContent = selected.size ? `Compare selected (${selected.size})` : "Compare selected";
}

function render(job) {
  let li = items.get(job.id);
  if (!li) {
    li = buildItem(job);
    items.set(job.id, li);
    insertSorted(li, job);
  }
  const title = jobTitle(job);
  li.className = `job status-${job.status}`;
  li.querySelector(".job-title").textContent = title;
  li.querySelector(".badge").textContent = job.status;
  const bar = li.querySelector("progress");
  bar.value = Number.isFinite(job.progress) ? job.progress : 0;
  bar.hidden = job.status !== "running" && job.status !== "queued";
  bar.setAttribute("aria-label", `progress of ${title}`);
  const box = li.querySelector("input[type=checkbox]");
  box.disabled = job.status !== "succeeded" || job.analysis === "characteristic";
  box.setAttribute("aria-label", `select ${title} for comparison`);
  if (box.disabled && selected.delete(job.id)) box.checked = false;
  li.querySelector(".meta").textContent = meta(job);
  showAccuracy(li.querySelector(".accuracy"), job.accuracy);
  const cancelButton = li.querySelector(".cancel");
  cancelButton.hidden = api.isTerminal(job.status);
  session.applyGuard(cancelButton, session.jobReason(job, "cancel"));
  session.applyGuard(li.querySelector(".delete"), session.jobReason(job, "delete"));
  if (job.id === currentId) li.setAttribute("aria-current", "true");
  emptyNote.hidden = true;
  updateCompare();
}

function meta(job) {
  const parts = [];
  // A list item carries `simulated_s`; a job fetched whole has its scenario instead.
  const simulated = job.simulated_s ?? job.scenario?.duration_s;
  if (job.analysis === "characteristic") parts.push("characteristic");
  else if (Number.isFinite(simulated)) parts.push(`${simulated} s sim.`);
  if (job.status === "running" && Number.isFinite(job.progress)) parts.push(`${Math.round(job.progress * 100)} %`);
  const ran = runSeconds(job);
  if (ran !== null && ran !== undefined) parts.push(`ran ${formatDuration(ran)}`);
  return parts.join(" · ");
}

/** The estimated error, marked when outside the tolerance; blank for a job without accuracy. */
function showAccuracy(slot, accuracy) {
  slot.textContent = accuracy ? formatError(accuracy.estimated_error_hz) : "";
  slot.classList.toggle("fail", accuracy?.within_tolerance === false);
  slot.title = accuracy
    ? `estimated frequency error: ${accuracy.within_tolerance ? "within" : "outside"} the tolerance ${formatSetting(accuracy.tolerance_hz)} Hz, step ${formatSetting(accuracy.step_s)} s (${accuracy.step_source})`
    : "";
}

function insertSorted(li, job) {
  // Newest first, by creation time (ids are time-ordered UUIDv7 as a tie-break).
  const key = (j) => `${j.created_at || ""}|${j.id}`;
  const mine = key(job);
  const after = [...list.children].find((other) => {
    const o = jobs.get(other.dataset.id);
    return o && key(o) < mine;
  });
  list.insertBefore(li, after || null);
}

function buildItem(job) {
  const id = job.id;
  const box = h("input", {
    type: "checkbox",
    onchange: (e) => {
      if (e.target.checked) selected.add(id);
      else selected.delete(id);
      updateCompare();
    },
  });
  return h(
    "li",
    { dataset: { id } },
    h("div", { class: "job-row" }, box, h("a", { class: "job-title", href: routes.job(id) }), h("span", { class: "accuracy" })),
    h("progress", { max: 1, value: 0 }),
    h(
      "div",
      { class: "job-row" },
      h("span", { class: "badge" }),
      h("span", { class: "meta" }),
      h("button", { type: "button", class: "small cancel", onclick: () => cancel(id) }, "Cancel"),
      h("button", { type: "button", class: "small danger delete", onclick: () => remove(id), "aria-label": `Delete ${jobTitle(job)}` }, "Delete"),
    ),
    h("p", { class: "field-error job-note", role: "alert" }),
  );
}

/** Submit a job, follow it in the list and open it; a rejection (ApiError) is the caller's to show. */
export async function run(submission) {
  const job = await api.submitJob(submission);
  track(job);
  routes.navigate(routes.job(job.id));
}

/** Say `text` where the action was attempted: `note` if given, else under the job in the list. */
function tell(id, note, text) {
  const slot = note || items.get(id)?.querySelector(".job-note");
  if (slot) slot.textContent = text;
  else alert(text);
}

/** Cancel a job; a refusal (e.g. a 403 naming who may) is said in `note` or in the job list. */
export async function cancel(id, note) {
  tell(id, note, "");
  try {
    upsert(await api.cancelJob(id));
  } catch (e) {
    tell(id, note, `Could not cancel: ${e.message}`);
  }
}

export async function remove(id, note) {
  const job = jobs.get(id);
  if (!confirm(`Delete ${job ? jobTitle(job) : "this job"} and its trace?`)) return;
  tell(id, note, "");
  try {
    await api.deleteJob(id);
  } catch (e) {
    if (!(e instanceof api.ApiError && e.status === 404)) {
      tell(id, note, `Could not delete: ${e.message}`);
      return;
    }
  }
  forgetDeleted(id);
}
