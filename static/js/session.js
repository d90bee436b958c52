// Who is signed in (ACCESS.md) and what that lets them do: the views ask here before they
// offer an action, and show the reason beside what they leave out or disable. The server
// decides in the end; a 403 it answers is shown where the action was attempted.

const ROLES = ["viewer", "editor", "admin"];
const LEVELS = ["read", "edit", "manage"];

/** `{user, role, auth}` from /api/v1/me or the login, or null while nobody is signed in. */
let who = null;
const listeners = new Set();

export const current = () => who;

export function setCurrent(next) {
  who = next ? { user: next.user, role: next.role, auth: next.auth } : null;
  for (const fn of listeners) fn(who);
}

/** `fn(who)` on every sign-in and sign-out. */
export function onChange(fn) {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

/** At least `role` (viewer < editor < admin). */
export const hasRole = (role) => Boolean(who) && ROLES.indexOf(who.role) >= ROLES.indexOf(role);
export const isAdmin = () => hasRole("admin");

/** Why an action that needs `role` is not offered, or null if it is. */
export const needsRole = (role) => (hasRole(role) ? null : `needs the ${role} role (you are ${who ? who.role : "not signed in"})`);

/** A job's cancel and delete: its owner or an admin. */
export function jobReason(job, verb) {
  if (!who) return "not signed in";
  if (isAdmin() || !job.owner || job.owner === who.user) return null;
  return `only its owner (${job.owner}) or an admin may ${verb} it`;
}

/** Why `scenario` (with `my_access`) does not allow `level` with the role `role`, or null. */
export function scenarioReason(scenario, level, role = "editor") {
  const byRole = needsRole(role);
  if (byRole) return byRole;
  const mine = scenario.my_access || "manage";
  if (LEVELS.indexOf(mine) >= LEVELS.indexOf(level)) return null;
  return `needs ${level} access to this scenario (you have ${mine})`;
}

/**
 * `attrs` for a button that `reason` (from the functions above) may forbid: disabled, with
 * the reason as its title and accessible description.
 */
export function guard(attrs, reason) {
  if (!reason) return attrs;
  return { ...attrs, disabled: true, title: `Not available: ${reason}`, "aria-description": reason };
}

/** The same on a button already drawn (e.g. when its job changes). */
export function applyGuard(button, reason) {
  button.disabled = Boolean(reason);
  if (reason) {
    button.title = `Not available: ${reason}`;
    button.setAttribute("aria-description", reason);
  } else {
    button.removeAttribute("title");
    button.removeAttribute("aria-description");
  }
}
