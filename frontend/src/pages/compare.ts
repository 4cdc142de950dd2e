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
    results?.reload();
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
  let results: ResultsPanel | null = null;

  // The view lives in the URL (shareable), without a hashchange that would rebuild the page.
  const saveView = () => history.replaceState(null, "", viewHash(ids, v));

  async function start(): Promise<void> {
    // One request for all the runs: their details, the metric keys they logged and their
    // labels; a missing id is reported, the rest still compared.
    const [batch, catalog] = await Promise.all([api.runBatch(ids), api.metricCatalog()]);
    if (disposed) return;
    const runs = batch.runs;
    const labels = new Map(runs.map((r) => [r.id, batch.labels[r.id] ?? `#${r.id}`]));
    clear(runsBox);
    for (const r of runs) {
      runsBox.append(h("a", { class: "chip", href: `#/run/${r.id}`, title: labels.get(r.id) }, `#${r.id} ${r.name || ""}`));
    }
    if (batch.missing.length) runsBox.append(h("span", { class: "state-inline-error" }, `not found: ${batch.missing.map((m) => `#${m}`).join(", ")}`));
    clear(curvesBox);
    if (!runs.length) {
      curvesBox.append(empty("None of these runs exist."));
      return;
    }
    const keys = batch.keys;
    if (!v.key || !keys.includes(v.key)) v.key = catalog.compare_keys.find((k) => keys.includes(k)) ?? keys[0] ?? "";
    curves = curvesPanel(curvesBox, { runs, labels, keys, view: v, onView: saveView, isDisposed });
    results = resultsPanel(resultsBox, probeAudio, probeVisual, pairedBox, runs.map((r) => r.id), v, isDisposed);
  }

  start().catch((err) => {
    if (disposed) return;
    clear(curvesBox);
    curvesBox.append(errorBox(err, () => location.reload()));
  });

  return () => {
    disposed = true;
    curves?.destroy();
    results?.destroy();
  };
}

