// Page bootstrap: the router (URL shapes in routes.js), colour scheme, plot resizing and
// the test hook.

import { render as archive } from "./archive.js";
import { render as compare } from "./compare.js";
import { render as editor } from "./editor.js";
import { initJobs, setCurrent } from "./jobs.js";
import { render as job } from "./jobview.js";
import { registry, widthOf } from "./plots.js";
import * as routes from "./routes.js";

// An honest hook for tests and curious users: the live uPlot instances, by name.
window.csdlab = { plots: registry };

const VIEWS = { archive, compare, editor, job };
const view = document.getElementById("view");
let dispose = () => {};

function route() {
  dispose();
  const { name, params } = routes.current();
  setCurrent(name === "job" ? params.id : null);
  const here = name === "archive" ? routes.archive() : name === "editor" ? routes.editor() : null;
  document.querySelectorAll(".topbar nav a").forEach((a) => {
    if (a.getAttribute("href") === here) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  dispose = VIEWS[name](view, params);
}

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

initJobs(document.getElementById("jobs"), {
  onCompare: (ids) => routes.navigate(routes.compare(ids)),
});
// After navigation the keyboard continues in the new content, not in the link just used.
routes.onNavigate(() => {
  route();
  view.focus({ preventScroll: true });
});
route();
