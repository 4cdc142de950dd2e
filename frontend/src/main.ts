// The dashboard's entry: banners, and one page at a time by the URL's hash.
import "uplot/dist/uPlot.min.css";
import "./style.css";
import { startHealthWatch } from "./banners";
import { startNotices } from "./notices";
import { clear, empty, errorBox, h, loading } from "./dom";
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
    const active = a.dataset.nav === route.page || (route.page === "run" && a.dataset.nav === "runs") || (route.page === "sweep" && a.dataset.nav === "sweeps");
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
    case "sweeps":
    case "sweep":
      document.title = route.page === "sweep" ? `Sweep ${route.id} · AVNav Lab` : "Sweeps · AVNav Lab";
      unmount = mountLazy(page, () => import("./pages/sweep").then((m) => (route.page === "sweep" ? m.mountSweep(page, route.id, route.params) : m.mountSweeps(page))));
      break;
    default:
      document.title = "AVNav Lab";
      page.append(empty(`No page at ${route.hash}. `, h("a", { href: "#/runs" }, "Go to the runs")));
  }
  window.scrollTo(0, 0);
}

/** A page in a chunk of its own (the sweep page's d3 modules load with it, not with every page). */
function mountLazy(page: HTMLElement, mount: () => Promise<() => void>): () => void {
  let disposed = false;
  let inner: (() => void) | null = null;
  page.append(loading("Loading…"));
  mount()
    .then((unmountInner) => {
      page.querySelector(":scope > .state-loading")?.remove();
      if (disposed) unmountInner();
      else inner = unmountInner;
    })
    .catch((err) => {
      clear(page);
      page.append(errorBox(err, () => location.reload()));
    });
  return () => {
    disposed = true;
    inner?.();
  };
}

if (!location.hash || location.hash === "#" || location.hash === "#/") history.replaceState(null, "", "#/runs");
window.addEventListener("hashchange", render);
startHealthWatch();
startNotices();
render();
