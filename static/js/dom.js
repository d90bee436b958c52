// Tiny DOM helpers: building elements, field errors, formatting shared by the views.

/**
 * `h("button", {class: "x", onclick: f, "aria-label": "..."}, "text", child)`.
 * Attributes starting with "on" become listeners; `false`/`null` attributes are left out.
 * `style` is an object of properties (`{background: "#123"}`), set through the CSSOM: the
 * page's CSP (`default-src 'self'`) refuses a `style` attribute.
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === false || value === null || value === undefined) continue;
    if (key.startsWith("on") && typeof value === "function") {
      el.addEventListener(key.slice(2), value);
    } else if (key === "class") {
      el.className = value;
    } else if (key === "style") {
      Object.assign(el.style, value);
    } else if (key === "dataset") {
      Object.assign(el.dataset, value);
    } else if (key in el && typeof value !== "string") {
      el[key] = value;
    } else {
      el.setAttribute(key, value === true ? "" : value);
    }
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : String(child));
  }
  return el;
}

/**
 * A routed view, `render(container, params) → dispose`, from `body(container, params, life)`:
 * an async function that draws the view and hands `life.add(teardown)` what it sets up
 * (streams, plots, listeners). `dispose` runs the teardowns, newest first, and sets
 * `life.ended`, which the body checks after each await so that a late answer draws nothing.
 */
export function routedView(body) {
  return (container, params) => {
    const teardowns = [];
    const life = { ended: false, add: (teardown) => teardowns.push(teardown) };
    body(container, params, life).catch((e) => {
      if (!life.ended) container.replaceChildren(h("p", { class: "problems" }, `Could not show this page: ${e.message}`));
    });
    return () => {
      life.ended = true;
      for (const teardown of teardowns.reverse()) teardown();
    };
  };
}

let uid = 0;
/** A unique id for label/aria wiring. */
export const nextId = (prefix) => `${prefix}-${++uid}`;

/** Candidate element paths for an API field, most specific first: a.b[2][0] → a.b[2] → a.b → a. */
function fieldPrefixes(field) {
  const out = [field];
  let rest = field;
  for (;;) {
    const m = rest.match(/^(.*)(\[\d+\]|\.[^.[\]]+)$/);
    if (!m || !m[1]) break;
    rest = m[1];
    out.push(rest);
  }
  return out;
}

/** Remove every message a previous `showFieldErrors` placed under `root`. */
export function clearFieldErrors(root) {
  root.querySelectorAll(".error-row").forEach((el) => el.remove());
  root.querySelectorAll(".field-error").forEach((el) => {
    el.textContent = "";
  });
  root.querySelectorAll("[aria-invalid]").forEach((el) => el.removeAttribute("aria-invalid"));
  root.querySelectorAll(".invalid").forEach((el) => el.classList.remove("invalid"));
}

/**
 * Put each `{field, message}` beside the element whose `data-field` names it (or names the
 * nearest enclosing path). Returns the errors no element claimed, for a general list.
 */
export function showFieldErrors(root, errors) {
  const unplaced = [];
  let firstInput = null;
  for (const error of errors) {
    const field = String(error.field || "");
    const target = field
      ? fieldPrefixes(field)
          .map((p) => root.querySelector(`[data-field="${CSS.escape(p)}"]`))
          .find(Boolean)
      : null;
    if (!target) {
      unplaced.push(error);
      continue;
    }
    target.classList.add("invalid");
    const inputs = target.matches("input, select, textarea")
      ? [target]
      : [...target.querySelectorAll("input, select, textarea")];
    const where = target.dataset.field === field ? "" : `${field}: `;
    const message = where + error.message;
    if (target.tagName === "TR") {
      const cols = target.children.length;
      const row = h("tr", { class: "error-row" }, h("td", { colspan: cols, class: "field-error", role: "alert" }, message));
      target.after(row);
    } else {
      const slot = target.querySelector(":scope > .field-error") || target.querySelector(".field-error");
      if (slot) {
        slot.textContent = slot.textContent ? `${slot.textContent}; ${message}` : message;
        if (slot.id) for (const input of inputs) input.setAttribute("aria-describedby", slot.id);
      } else {
        unplaced.push(error);
      }
    }
    for (const input of inputs) input.setAttribute("aria-invalid", "true");
    firstInput = firstInput || inputs[0] || null;
  }
  firstInput?.focus();
  return unplaced;
}

/** A titled card (`section.card` with an h3) holding `content`, or `emptyText` as a hint when it is null. */
export function titledCard(title, content, emptyText) {
  return h("section", { class: "card" }, h("h3", {}, title), content ?? h("p", { class: "hint" }, emptyText));
}

/** A problems box's content: `title` in bold, then the API's errors `[{field?, message}]`, if any. */
export function problemList(title, errors) {
  return h(
    "div",
    {},
    h("p", {}, h("strong", {}, title)),
    errors?.length ? h("ul", {}, ...errors.map((e) => h("li", {}, e.field ? [h("code", {}, e.field), " — "] : null, e.message))) : null,
  );
}

export function formatDuration(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  if (seconds < 1) return `${Math.round(seconds * 1000)} ms`;
  if (seconds < 120) return `${seconds.toFixed(1)} s`;
  return `${Math.floor(seconds / 60)} min ${Math.round(seconds % 60)} s`;
}

export function formatTime(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString(undefined, { month: "short", day: "numeric", hour: "2-digit", minute: "2-digit", second: "2-digit" });
}

/** Wall-clock run time of a job: the server's `duration_s` once reported, else from its timestamps. */
export function runSeconds(job) {
  if (Number.isFinite(job.duration_s)) return job.duration_s;
  if (!job.started_at) return null;
  const end = job.finished_at ? new Date(job.finished_at) : new Date();
  return (end - new Date(job.started_at)) / 1000;
}

export function jobTitle(job) {
  return job.label || `job ${String(job.id).slice(0, 8)}`;
}

/** Copy text to the clipboard; falls back to a selected textarea where the API is refused. */
export async function copyText(text) {
  try {
    await navigator.clipboard.writeText(text);
    return true;
  } catch {
    const area = h("textarea", { class: "offscreen", readonly: true }, text);
    document.body.append(area);
    area.select();
    const ok = document.execCommand("copy");
    area.remove();
    return ok;
  }
}
