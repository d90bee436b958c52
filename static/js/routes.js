// The page's URLs: the one module that knows their shapes and touches location.hash.
//   #/new                 the scenario editor
//   #/jobs/{id}           one job (link to it by URL)
//   #/compare/{id},{id}   several jobs overlaid
//   #/archive[/{id}]      the scenario archive, one archived scenario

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

export function navigate(href) {
  location.hash = href;
}

/** `fn()` after every navigation, by link, by `navigate` or by the browser's history. */
export const onNavigate = (fn) => addEventListener("hashchange", fn);

const SHAPES = [
  ["job", /^#\/jobs\/([^/?#]+)$/, (m) => ({ id: decode(m[1]) })],
  ["compare", /^#\/compare\/([^/?#]+)$/, (m) => ({ ids: m[1].split(",").map(decode).filter(Boolean) })],
  ["archive", /^#\/archive(?:\/([^/?#]+))?$/, (m) => ({ id: m[1] ? decode(m[1]) : null })],
];

/** The route in the address bar: `{name, params}`; anything unknown is the editor. */
export function current() {
  for (const [name, pattern, params] of SHAPES) {
    const m = location.hash.match(pattern);
    if (m) return { name, params: params(m) };
  }
  return { name: "editor", params: {} };
}
