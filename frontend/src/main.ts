// The dashboard's entry: banners, and one page at a time by the URL's hash.
import "uplot/dist/uPlot.min.css";
import "./style.css";
import { startHealthWatch } from "./banners";
import { startNotices } from "./notices";
import { empty, h } from "./dom";
import { mountCompare } from "./pages/compare";
import { mountLaunch } from "./pages/launch";
import { mountRun } from "./pages/run";
import { mountRuns } from "./pages/runs";
import { parseRoute } from "./router";

const app = document.getElementById("app")!;
let unmount: (() => void) | null = null;

function render(): void {
  const route = parseRoute(location.hash);
  unmount?.();
  unmount = null;
  app.replaceChildren();
  const page = h("div", { class: `page page-${route.page}` });
  app.append(page);
  for (const a of document.querySelectorAll<HTMLAnchorElement>("nav a[data-nav]")) {
    const active = a.dataset.nav === route.page || (route.page === "run" && a.dataset.nav === "runs");
    a.classList.toggle("active", active);
    if (active) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  switch (route.page) {
    case "runs":
      document.title = "Runs · AVNav Lab";
      unmount = mountRuns(page, route.params);
      break;
    case "launch":
      document.title = "Launch · AVNav Lab";
      unmount = mountLaunch(page);
      break;
    case "run":
      document.title = `Run ${route.id} · AVNav Lab`;
      unmount = mountRun(page, route.id);
      break;
    case "compare":
      document.title = "Compare · AVNav Lab";
      unmount = mountCompare(page, route.runs, route.params);
      break;
    default:
      document.title = "AVNav Lab";
      page.append(empty(`No page at ${route.hash}. `, h("a", { href: "#/runs" }, "Go to the runs")));
  }
  window.scrollTo(0, 0);
}

if (!location.hash || location.hash === "#" || location.hash === "#/") history.replaceState(null, "", "#/runs");
window.addEventListener("hashchange", render);
startHealthWatch();
startNotices();
render();
