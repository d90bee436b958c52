// Page bootstrap: the router (URL shapes in routes.js), colour scheme, plot resizing and
// the test hook.

import { renderArchive } from "./archive.js";
import { loadIntoEditor, renderEditor } from "./editor.js";
import { leaveCompare, renderCompare } from "./compare.js";
import { initJobs, setCurrent, track } from "./jobs.js";
import { leaveJobView, renderJobView } from "./jobview.js";
import { destroyPlots, registry, widthOf } from "./plots.js";
import * as routes from "./routes.js";

// An honest hook for tests and curious users: the live uPlot instances, by name.
window.csdlab = { plots: registry };

const view = document.getElementById("view");

async function route() {
  leaveJobView();
  leaveCompare();
  destroyPlots();
  const { name, params } = routes.current();
  setCurrent(name === "job" ? params.id : null);
  const here = name === "archive" ? routes.archive() : name === "editor" ? routes.editor() : null;
  document.querySelectorAll(".topbar nav a").forEach((a) => {
    if (a.getAttribute("href") === here) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  try {
    if (name === "job") {
      await renderJobView(view, params.id, {
        onEdit: (j) => {
          loadIntoEditor({ scenario: j.scenario, analysis: j.analysis, label: j.label ? `${j.label} (edited)` : "", source: `job ${j.id}` });
          routes.navigate(routes.editor());
        },
      });
    } else if (name === "archive") {
      await renderArchive(view, params.id, {
        onLoad: (picked) => {
          loadIntoEditor(picked);
          routes.navigate(routes.editor());
        },
      });
    } else if (name === "compare") {
      await renderCompare(view, params.ids);
    } else {
      await renderEditor(view, {
        onSubmitted: (j) => {
          track(j);
          routes.navigate(routes.job(j.id));
        },
      });
    }
  } catch (e) {
    view.replaceChildren(Object.assign(document.createElement("p"), { className: "problems", textContent: `Could not show this page: ${e.message}` }));
  }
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
routes.onNavigate(() => route().then(() => view.contains(document.activeElement) || view.focus({ preventScroll: true })));
route();
