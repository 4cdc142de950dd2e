// The compare page: curves of several runs (per run, or grouped over seeds by the server),
// the paper's results table, the modality probes, the paired comparison and the exports, each
// a panel of ../compare/ fed by one request for the runs.
import { api } from "../api";
import { curvesPanel } from "../compare/curves-panel";
import { resultsPanel, type ResultsPanel } from "../compare/results-panel";
import { viewFromParams, viewHash, type CompareView } from "../compare/view";
import { clear, empty, errorBox, h, loading } from "../dom";
import type { Panel } from "../panel";
import { compareHash } from "../router";
import type { RunDetail } from "../types";
import { selection } from "./runs";

export function mountCompare(root: HTMLElement, ids: number[], params: URLSearchParams): () => void {
  let disposed = false;
  const isDisposed = () => disposed;
  const v: CompareView = viewFromParams(params);
  if (!ids.length) {
    root.append(
      h("div", { class: "page-head" }, h("h1", {}, "Compare")),
      empty(
        "Select runs on the ",
        h("a", { href: "#/runs" }, "Runs page"),
        " and press Compare.",
        selection.size ? h("div", {}, h("a", { class: "btn btn-primary", href: compareHash([...selection].sort((a, b) => a - b)) }, `Compare the ${selection.size} selected`)) : null,
      ),
    );
    return () => undefined;
  }

  const headBox = h("div", { class: "page-head" }, h("h1", {}, `Compare ${ids.length} run${ids.length === 1 ? "" : "s"}`));
  const runsBox = h("div", { class: "run-chips" });
  const curvesBox = h("div", {});
  const resultsBox = h("div", {});
  const pairedBox = h("div", { id: "paired" });
  const probeAudio = h("div", {});
  const probeVisual = h("div", {});
  const splitSel = h("select", { id: "compare-split", "aria-label": "split" }, h("option", { value: "val" }, "val"), h("option", { value: "test" }, "test"));
  splitSel.value = v.split;
  splitSel.addEventListener("change", () => {
    v.split = splitSel.value as CompareView["split"];
    saveView();
    results.reload();
  });

  root.append(
    headBox,
    runsBox,
    h("section", { class: "card" }, h("h2", {}, "Curves"), curvesBox),
    h("section", { class: "card" }, h("div", { class: "section-head" }, h("h2", {}, "Results (Table 1)"), h("label", {}, "split ", splitSel)), resultsBox),
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Paired comparison"),
      h("p", { class: "field-hint" }, "Method A minus method B on the episodes both were evaluated on: Welch's test over training seeds, equivalence (TOST) within the margin."),
      pairedBox,
    ),
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Modality probes"),
      h("p", { class: "field-hint" }, "The same evaluation with one input blanked: how much each modality carries."),
      h("div", { class: "probe-grid" }, h("div", {}, h("h3", {}, "Audio blanked"), probeAudio), h("div", {}, h("h3", {}, "Visual blanked"), probeVisual)),
    ),
  );
  curvesBox.append(loading("Loading runs…"));
  let curves: Panel | null = null;

  // The view lives in the URL (shareable), without a hashchange that would rebuild the page.
  const saveView = () => history.replaceState(null, "", viewHash(ids, v));
  /** Other runs compared: a new page (its URL keeps the rest of the view). */
  const goTo = (next: number[]) => {
    if (next.length) location.hash = viewHash([...new Set(next)], v);
  };

  // Every request at once: the runs (without their results: Table 1 has them), the tables
  // and, once the runs are in, the curves and the paired verdict.
  const batch = Promise.all([api.runBatch(ids, false), api.metricCatalog()]);
  const details = batch.then(([b]) => new Map(b.runs.map((r) => [r.id, r])));
  const results: ResultsPanel = resultsPanel(resultsBox, probeAudio, probeVisual, pairedBox, ids, v, details, saveView, isDisposed);

  async function start(): Promise<void> {
    // A missing id is reported, the rest still compared.
    const [found, catalog] = await batch;
    if (disposed) return;
    const runs = found.runs;
    const labels = new Map(runs.map((r) => [r.id, found.labels[r.id] ?? `#${r.id}`]));
    renderChips(runs, labels, found.missing);
    clear(curvesBox);
    if (!runs.length) {
      curvesBox.append(empty("None of these runs exist."));
      return;
    }
    const keys = found.keys;
    if (!v.key || !keys.includes(v.key)) v.key = catalog.compare_keys.find((k) => keys.includes(k)) ?? keys[0] ?? "";
    curves = curvesPanel(curvesBox, { runs, labels, keys, view: v, onView: saveView, isDisposed });
  }

  /** The runs compared, each removable, and a field to add more by id. */
  function renderChips(runs: RunDetail[], labels: Map<number, string>, missing: number[]): void {
    clear(runsBox);
    for (const r of runs) {
      const remove = h("button", { class: "chip-remove", type: "button", title: `compare without #${r.id}`, "aria-label": `remove run ${r.id}`, "data-run": String(r.id), disabled: ids.length < 2 }, "×");
      remove.addEventListener("click", () => goTo(ids.filter((i) => i !== r.id)));
      runsBox.append(h("span", { class: "chip" }, h("a", { href: `#/run/${r.id}`, title: labels.get(r.id) }, `#${r.id} ${r.name || ""}`), remove));
    }
    if (missing.length) runsBox.append(h("span", { class: "state-inline-error" }, `not found: ${missing.map((m) => `#${m}`).join(", ")}`));
    const input = h("input", { id: "add-runs", type: "text", inputmode: "numeric", placeholder: "run ids, e.g. 12, 14", "aria-label": "runs to add", size: 14 });
    const problem = h("span", { class: "state-inline-error", id: "add-runs-error" });
    const add = h("form", { class: "add-runs" }, input, h("button", { class: "btn btn-small", type: "submit" }, "Add"), problem);
    add.addEventListener("submit", (e) => {
      e.preventDefault();
      const words = input.value.split(/[\s,#]+/).filter(Boolean);
      const bad = words.filter((w) => !/^[1-9][0-9]{0,8}$/.test(w));
      if (!words.length || bad.length) {
        problem.textContent = bad.length ? `not a run id: ${bad.join(", ")}` : "give run ids, e.g. 12, 14";
        return;
      }
      goTo([...ids, ...words.map(Number)]);
    });
    runsBox.append(add);
  }

  start().catch((err) => {
    if (disposed) return;
    clear(curvesBox);
    curvesBox.append(errorBox(err, () => location.reload()));
  });

  return () => {
    disposed = true;
    curves?.destroy();
    results.destroy();
  };
}

