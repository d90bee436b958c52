// Page bootstrap: who is signed in (session.js) and the top bar that shows it, the router
// (URL shapes in routes.js), colour scheme, plot resizing and the test hook.

import * as api from "./api.js";
import { render as archive } from "./archive.js";
import { render as compare } from "./compare.js";
import { h } from "./dom.js";
import { render as editor } from "./editor.js";
import { initJobs, setCurrent, stopJobs } from "./jobs.js";
import { render as job } from "./jobview.js";
import { render as login } from "./login.js";
import { registry, widthOf } from "./plots.js";
import * as routes from "./routes.js";
import * as session from "./session.js";
import { render as studies } from "./studies.js";
import { render as tokens } from "./tokens.js";
import { render as users } from "./users.js";

// An honest hook for tests and curious users: the live uPlot instances, by name.
window.csdlab = { plots: registry };

const VIEWS = { archive, compare, editor, job, login, studies, tokens, users };
const NAV = { archive: routes.archive(), studies: routes.studies(), editor: routes.editor(), tokens: routes.tokens(), users: routes.users() };
const view = document.getElementById("view");
let dispose = () => {};
let booted = false;

function route() {
  if (!booted) return;
  dispose();
  dispose = () => {};
  const { name, params } = routes.current();
  if (name !== "login" && !session.current()) {
    routes.replace(routes.login(routes.here()));
    return;
  }
  setCurrent(name === "job" ? params.id : null);
  document.querySelectorAll(".topbar nav a").forEach((a) => {
    if (a.getAttribute("href") === NAV[name]) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  dispose = VIEWS[name](view, params);
}

// Who is signed in: the top bar names them, the job list is theirs to see while signed in.
const who = document.getElementById("who");
const layout = document.getElementById("layout");
const jobsPanel = document.getElementById("jobs");

async function signOut(button) {
  button.disabled = true;
  try {
    await api.logout();
  } catch (e) {
    button.disabled = false;
    button.title = `Could not sign out: ${e.message}`;
    who.append(h("span", { class: "field-error", role: "alert" }, `Could not sign out: ${e.message}`));
    return;
  }
  session.setCurrent(null);
  routes.replace(routes.login());
}

session.onChange((now) => {
  stopJobs();
  layout.classList.toggle("signed-out", !now);
  document.getElementById("nav-users").hidden = !session.isAdmin();
  document.getElementById("nav-tokens").hidden = !now || now.auth === "none";
  if (!now) {
    who.replaceChildren();
    return;
  }
  if (now.auth === "none") {
    who.replaceChildren(h("span", { class: "who-name", id: "who-user", title: "This server runs with --auth none" }, "local (no sign-in)"));
  } else {
    const out = h("button", { type: "button", class: "small", id: "sign-out", onclick: () => signOut(out) }, "Sign out");
    who.replaceChildren(
      h("span", { class: "who-name", "aria-label": `Signed in as ${now.user}, role ${now.role}` }, h("strong", { id: "who-user" }, now.user), " ", h("span", { class: "badge", id: "who-role" }, now.role)),
      out,
    );
  }
  initJobs(jobsPanel, { onCompare: (ids) => routes.navigate(routes.compare(ids)) });
});

// Any 401 (the session ended, or never began): to the login screen, and back here after it.
api.onUnauthorized(() => {
  if (session.current()) session.setCurrent(null);
  if (routes.current().name !== "login") routes.replace(routes.login(routes.here()));
});

// Colour scheme: follows the system unless the user picks one; remembered per browser.
// `data-scheme` on <html> is the scheme in force, the one app.css keys its colours on.
const THEMES = ["auto", "light", "dark"];
const themeButton = document.getElementById("theme");
const systemDark = matchMedia("(prefers-color-scheme: dark)");
let theme = THEMES.includes(localStorage.getItem("csdlab-theme")) ? localStorage.getItem("csdlab-theme") : "auto";
function applyTheme() {
  const scheme = theme === "auto" ? (systemDark.matches ? "dark" : "light") : theme;
  document.documentElement.dataset.scheme = scheme;
  themeButton.textContent = `Theme: ${theme}`;
  themeButton.setAttribute("aria-label", `Colour scheme: ${theme} (now ${scheme}); press to change`);
}
themeButton.addEventListener("click", () => {
  theme = THEMES[(THEMES.indexOf(theme) + 1) % THEMES.length];
  localStorage.setItem("csdlab-theme", theme);
  applyTheme();
  route(); // plots take their colours when they are drawn
});
systemDark.addEventListener("change", () => {
  if (theme !== "auto") return;
  applyTheme();
  route();
});
applyTheme();

let resizeTimer = null;
addEventListener("resize", () => {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => {
    for (const plot of Object.values(registry)) {
      plot.setSize({ width: widthOf(plot.root.parentElement), height: plot.height });
    }
  }, 150);
});

// After navigation the keyboard continues in the new content, not in the link just used.
routes.onNavigate(() => {
  route();
  view.focus({ preventScroll: true });
});

async function boot() {
  try {
    session.setCurrent(await api.me());
  } catch (e) {
    if (!(e instanceof api.ApiError && e.status === 401)) {
      view.replaceChildren(h("div", { class: "card problems" }, h("h2", {}, "Could not reach csdlab"), h("p", {}, e.message), h("button", { type: "button", onclick: () => location.reload() }, "Try again")));
      return;
    }
  }
  booted = true;
  route();
}
boot();
