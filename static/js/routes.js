// The page's URLs: the one module that knows their shapes and touches location.hash.
//   #/new                 the scenario editor
//   #/jobs/{id}           one job (link to it by URL)
//   #/compare/{id},{id}   several jobs overlaid
//   #/archive[/{id}]      the scenario archive, one archived scenario
//   #/studies             the studies, and the form that defines one
//   #/studies/{id}[?plot=&metric=]  one study, read with the chosen plot and metric
//   #/login[?next=#/…]    the login screen; after signing in, the page goes to `next`
//   #/tokens              the signed-in user's API tokens
//   #/users               the user accounts (admins)

const encode = encodeURIComponent;
/** A malformed escape is left as typed: the view then says it finds no such id. */
function decode(text) {
  try {
    return decodeURIComponent(text);
  } catch {
    return text;
  }
}

export const editor = () => "#/new";
export const job = (id) => `#/jobs/${encode(id)}`;
export const compare = (ids) => `#/compare/${ids.map(encode).join(",")}`;
export const archive = (id) => (id ? `#/archive/${encode(id)}` : "#/archive");

/** `#/studies`, or one study with its view choices `{plot, metric}` (empty ones left out). */
export function studies(id, choices = {}) {
  if (!id) return "#/studies";
  const q = new URLSearchParams(Object.entries(choices).filter(([, v]) => v)).toString();
  return `#/studies/${encode(id)}${q ? `?${q}` : ""}`;
}
export const tokens = () => "#/tokens";
export const users = () => "#/users";
/** The login screen, remembering `next` (a route of this page) to return to. */
export const login = (next) => (next && next.startsWith("#/") && !next.startsWith("#/login") ? `#/login?next=${encode(next)}` : "#/login");
/** Where the user is now, for `login(here())`. */
export const here = () => location.hash || editor();

export function navigate(href) {
  location.hash = href;
}

/** Go to `href` without leaving the current URL in the history (e.g. past the login screen). */
export function replace(href) {
  location.replace(href);
}

/** Put `href` in the address bar without a navigation (a view recording its own choices). */
export function replaceQuietly(href) {
  history.replaceState(null, "", href);
}

/** `fn()` after every navigation, by link, by `navigate` or by the browser's history. */
export const onNavigate = (fn) => addEventListener("hashchange", fn);

const SHAPES = [
  ["job", /^#\/jobs\/([^/?#]+)$/, (m) => ({ id: decode(m[1]) })],
  ["compare", /^#\/compare\/([^/?#]+)$/, (m) => ({ ids: m[1].split(",").map(decode).filter(Boolean) })],
  ["archive", /^#\/archive(?:\/([^/?#]+))?$/, (m) => ({ id: m[1] ? decode(m[1]) : null })],
  ["studies", /^#\/studies(?:\/([^/?#]+))?(?:\?([^#]*))?$/, (m) => ({ id: m[1] ? decode(m[1]) : null, ...Object.fromEntries(new URLSearchParams(m[2] || "")) })],
  ["login", /^#\/login(?:\?next=([^#]*))?$/, (m) => ({ next: m[1] ? decode(m[1]) : null })],
  ["tokens", /^#\/tokens$/, () => ({})],
  ["users", /^#\/users$/, () => ({})],
];

/** The route in the address bar: `{name, params}`; anything unknown is the editor. */
export function current() {
  for (const [name, pattern, params] of SHAPES) {
    const m = location.hash.match(pattern);
    if (m) return { name, params: params(m) };
  }
  return { name: "editor", params: {} };
}
