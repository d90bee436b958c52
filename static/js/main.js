// Page bootstrap: hash routes, colour scheme, plot resizing and the test hook.
//   #/new                 the scenario editor
//   #/jobs/{id}           one job (link to it by URL)
//   #/compare/{id},{id}   several jobs overlaid
//   #/archive[/{id}]      the scenario archive, one archived scenario

import { renderArchive } from "./archive.js";
import { jobHref } from "./dom.js";
import { loadIntoEditor, renderEditor } from "./editor.js";
import { leaveCompare, renderCompare } from "./compare.js";
import { initJobs, setCurrent, track } from "./jobs.js";
import { leaveJobView, renderJobView } from "./jobview.js";
import { destroyPlots, registry, widthOf } from "./plots.js";

// An honest hook for tests and curious users: the live uPlot instances, by name.
window.csdlab = { plots: registry };

const view = document.getElementById("view");

async function route() {
  const hash = location.hash || "#/new";
  leaveJobView();
  leaveCompare();
  destroyPlots();
  const job = hash.match(/^#\/jobs\/([^/?#]+)$/);
  const compare = hash.match(/^#\/compare\/([^/?#]+)$/);
  const archive = hash.match(/^#\/archive(?:\/([^/?#]+))?$/);
  setCurrent(job ? decodeURIComponent(job[1]) : null);
  document.querySelectorAll(".topbar nav a").forEach((a) => {
    const here = archive ? "#/archive" : !job && !compare ? "#/new" : null;
    if (a.getAttribute("href") === here) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  try {
    if (job) {
      await renderJobView(view, decodeURIComponent(job[1]), {
        onEdit: (j) => {
          loadIntoEditor({ scenario: j.scenario, analysis: j.analysis, label: j.label ? `${j.label} (edited)` : "", source: `job ${j.id}` });
          location.hash = "#/new";
        },
      });
    } else if (archive) {
      await renderArchive(view, archive[1] ? decodeURIComponent(archive[1]) : null, {
        onLoad: (picked) => {
          loadIntoEditor(picked);
          location.hash = "#/new";
        },
      });
    } else if (compare) {
      await renderCompare(view, compare[1].split(",").map(decodeURIComponent).filter(Boolean));
    } else {
      await renderEditor(view, {
        onSubmitted: (j) => {
          track(j);
          location.hash = jobHref(j.id);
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
  onCompare: (ids) => (location.hash = `#/compare/${ids.map(encodeURIComponent).join(",")}`),
});
// After navigation the keyboard continues in the new content, not in the link just used.
addEventListener("hashchange", () => route().then(() => view.contains(document.activeElement) || view.focus({ preventScroll: true })));
route();
