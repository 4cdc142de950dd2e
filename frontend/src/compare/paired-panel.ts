// The paired comparison of two groups of runs (cells of the results table): A minus B on the
// episodes both were evaluated on, Welch over seeds, equivalence within a margin, a forest plot;
// with more B groups ticked, the claims as one family with Holm-adjusted p beside the raw ones
// (GET /api/compare/family, as `avnav study`). The choice lives in the page's URL.
import { api, ApiError, urls } from "../api";
import { clear, empty, errorBox, exportLink, h, loading } from "../dom";
import { forestPlot } from "../forest";
import type { Panel } from "../panel";
import type { Comparison, Family, ResultsTable, RunDetail, TableCell } from "../types";
import { comparableOf, configDiff, incomparable, METHOD_FIELD, type Comparable } from "./groups";
import type { CompareView } from "./view";

interface GroupOption {
  key: string;
  label: string;
  runs: number[];
  unmeasured: string[];
  comparable: Comparable;
  fusions: string[];
  sounds: string;
}

export function pairedPanel(
  pairedBox: HTMLElement,
  table: ResultsTable,
  v: CompareView,
  details: Map<number, RunDetail>,
  onView: () => void,
  isDisposed: () => boolean,
): Panel {
  let pairedSeq = 0;
  let stopped = false;
  const disposed = () => stopped || isDisposed();
  const runsOf = (ids: number[]) => ids.map((i) => details.get(i)).filter((r): r is RunDetail => !!r);
  clear(pairedBox);
  const options: GroupOption[] = [];
  for (const row of table.rows) {
    for (const sounds of ["heard", "unheard"] as const) {
      const cell = row.cells[sounds];
      if (!cell) continue;
      const runs = runsOf(cell.runs);
      options.push({
        key: `${row.label}|${sounds}`,
        label: `${row.label}, ${sounds} (${cell.n} run${cell.n === 1 ? "" : "s"})`,
        runs: cell.runs,
        unmeasured: unmeasured(cell),
        comparable: comparableOf(runs),
        fusions: [...new Set(runs.map((r) => r.fusion))],
        sounds,
      });
    }
  }
  if (options.length < 2) {
    pairedBox.append(empty(`A comparison needs two groups of runs evaluated on ${table.split}; these runs make ${options.length}.`));
    return { destroy: () => (stopped = true) };
  }
  const byKey = (k: string) => options.find((o) => o.key === k);
  const why = (o: GroupOption) => incomparable(byKey(v.a)!.comparable, o.comparable);
  const comparableTo = (a: string) => options.filter((o) => o.key !== a && !incomparable(byKey(a)!.comparable, o.comparable));
  resolveClaims();
  if (!byKey(v.a) || !comparableTo(v.a).length) {
    // A group with something to compare with, CRFN's first.
    const can = options.filter((o) => comparableTo(o.key).length);
    v.a = (can.find((o) => o.key.startsWith("CRFN")) ?? can[0] ?? options[0]).key;
  }
  const pickB = () => {
    const rest = comparableTo(v.a);
    if (rest.some((o) => o.key === v.b)) return;
    v.b = (rest.find((o) => o.key.startsWith("AV-Nav")) ?? rest[0])?.key ?? "";
  };
  pickB();

  /** `claims` of the URL (the study note's link): its first claim as A − B, all of them the
   * family, on `sounds`; groups found by their runs' fusion. */
  function resolveClaims(): void {
    if (!v.claims) return;
    const group = (fusion: string) => options.find((o) => o.fusions.length === 1 && o.fusions[0] === fusion && (!v.sounds || o.sounds === v.sounds));
    const pairs = v.claims.split(",").map((c) => c.split(":").map(group));
    v.claims = v.sounds = "";
    const first = pairs[0];
    if (!first || !first[0] || !first[1]) return;
    v.a = first[0].key;
    v.b = first[1].key;
    v.family = pairs.filter(([a, b]) => a?.key === v.a && b).map(([, b]) => b!.key);
  }

  const aSel = h("select", { id: "paired-a", "aria-label": "A" });
  const bSel = h("select", { id: "paired-b", "aria-label": "B" });
  const familyBox = h("div", { id: "paired-family-choice", class: "family-choice" });
  function fillSelects(): void {
    clear(aSel);
    for (const o of options) {
      const none = comparableTo(o.key).length === 0;
      aSel.append(h("option", { value: o.key, selected: o.key === v.a, disabled: none, title: none ? "no other group of the same dataset, sounds and simulator version" : "" }, o.label + (none ? " — nothing comparable" : "")));
    }
    clear(bSel);
    for (const o of options) {
      if (o.key === v.a) continue;
      const reason = why(o);
      // Offered only when comparable; the rest are listed, greyed, with the reason.
      bSel.append(h("option", { value: o.key, selected: o.key === v.b, disabled: !!reason, title: reason ? `not comparable: ${reason}` : "" }, o.label + (reason ? ` — not comparable (${reason})` : "")));
    }
    clear(familyBox);
    const others = comparableTo(v.a).filter((o) => o.key !== v.b);
    v.family = v.family.filter((k) => k !== v.b && others.some((o) => o.key === k));
    if (!others.length) return;
    familyBox.append(h("span", { class: "muted" }, "Also test A against (one family, Holm): "));
    for (const o of others) {
      const box = h("input", { type: "checkbox", value: o.key, checked: v.family.includes(o.key), "data-key": o.key });
      box.addEventListener("change", () => {
        v.family = others.filter((x) => (x.key === o.key ? box.checked : v.family.includes(x.key))).map((x) => x.key);
        onView();
        void loadPaired();
      });
      familyBox.append(h("label", { class: "family-option" }, box, ` ${o.label}`));
    }
  }
  aSel.addEventListener("change", () => {
    v.a = aSel.value;
    pickB();
    changed();
  });
  bSel.addEventListener("change", () => {
    v.b = bSel.value;
    changed();
  });
  function changed(): void {
    fillSelects();
    syncMetric();
    onView();
    void loadPaired();
  }
  const metric = h("select", { id: "paired-metric", "aria-label": "metric" }, ...["spl", "sr", "sna"].map((m) => h("option", { value: m, selected: m === v.metric }, m.toUpperCase())));
  metric.addEventListener("change", () => {
    v.metric = metric.value;
    onView();
    void loadPaired();
  });
  /** A metric one of the two groups did not measure (runs trained elsewhere without SNA)
   * cannot be compared: not offered, and SPL instead if it was chosen. */
  function syncMetric(): void {
    const missing = new Set([v.a, v.b].flatMap((k) => byKey(k)?.unmeasured ?? []));
    for (const opt of metric.querySelectorAll("option")) {
      opt.disabled = missing.has(opt.value);
      opt.title = opt.disabled ? `${opt.value.toUpperCase()} was not measured by every run of these groups` : "";
    }
    if (missing.has(v.metric)) v.metric = "spl";
    metric.value = v.metric;
  }
  fillSelects();
  syncMetric();
  onView();
  const margin = h("input", { id: "paired-margin", type: "number", min: 0.1, step: 0.5, value: String(v.margin), "aria-label": "equivalence margin" });
  margin.addEventListener("change", () => {
    const m = Number(margin.value);
    if (Number.isFinite(m) && m > 0 && m <= 100) v.margin = m;
    onView();
    void loadPaired();
  });
  const diffBox = h("div", { id: "paired-config" });
  const result = h("div", { id: "paired-result" });
  const familyResult = h("div", { id: "paired-family" });
  pairedBox.append(
    h(
      "div",
      { class: "toolbar" },
      h("label", {}, "A ", aSel),
      h("label", {}, "minus B ", bSel),
      h("label", {}, "metric ", metric),
      h("label", {}, "margin ± ", margin, " points"),
    ),
    familyBox,
    diffBox,
    result,
    familyResult,
  );

  async function loadPaired(): Promise<void> {
    const seq = ++pairedSeq;
    const a = byKey(v.a);
    const b = byKey(v.b);
    clear(result);
    clear(familyResult);
    clear(diffBox);
    if (!a || !b) {
      result.append(empty("No group of these runs can be compared with A: a comparison needs the same dataset, sounds and simulator version."));
      return;
    }
    diffBox.append(configNote(configDiff(runsOf(a.runs), runsOf(b.runs))));
    result.append(loading("Comparing…"));
    const family = [b, ...v.family.map(byKey).filter((o): o is GroupOption => !!o)];
    try {
      const [c, fam] = await Promise.all([
        api.compare(a.runs, b.runs, v.metric, table.split, v.margin),
        family.length > 1 ? api.family(a.runs, family.map((o) => o.runs), v.metric, table.split, v.margin) : Promise.resolve(null),
      ]);
      if (disposed() || seq !== pairedSeq) return;
      clear(result);
      const verdict = c.significant ? "verdict-significant" : c.equivalent ? "verdict-equivalent" : "verdict-open";
      const poi = c.probability_of_improvement;
      const adjusted = fam ? fam.claims[0] : null;
      result.append(
        h("p", { id: "paired-verdict", class: `paired-verdict ${verdict}` }, c.sentence + "."),
        adjusted
          ? h(
              "p",
              { id: "paired-holm", class: "paired-holm" },
              `Holm over the family's ${fam!.claims.length} claims: p = ${pText(adjusted.p_holm)} (raw ${pText(adjusted.p)}), TOST p = ${pText(adjusted.p_equivalence_holm)}: ${adjusted.verdict}.`,
            )
          : h("span", { hidden: true }),
        sensitivityNote(c),
        forestPlot(c),
        h(
          "div",
          { class: "field-hint" },
          `n = ${c.n_a} vs ${c.n_b} runs, ${c.episodes} shared ${c.split} episodes per run, ${c.draws.join("/")} draw(s); ` +
            `equivalence p = ${c.p_equivalence.toPrecision(2)}; P(A > B) = ${poi.mean.toFixed(2)} [${poi.low.toFixed(2)}, ${poi.high.toFixed(2)}] over runs. ` +
            `Checkpoints: ${Object.entries(c.checkpoints).map(([r, u]) => (u === null ? `#${r} (not numbered)` : `#${r} @ ${u}`)).join(", ")}.`,
        ),
        pairedExports(a.runs, b.runs, v.metric, table.split, v.margin),
      );
      if (fam) familyResult.append(familyTable(fam));
    } catch (err) {
      if (disposed() || seq !== pairedSeq) return;
      clear(result);
      result.append(refusal(err) ?? errorBox(err, () => void loadPaired()));
    }
  }
  void loadPaired();
  return { destroy: () => (stopped = true) };
}

const pText = (p: number | null) => (p === null ? "—" : p.toPrecision(2));

/** The family's claims, raw p beside the Holm-adjusted ones, the verdict by the latter. */
function familyTable(fam: Family): HTMLElement {
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { id: "family-table", class: "data compact" },
      h("thead", {}, h("tr", {}, ...["claim", `difference [95 % CI] (${fam.metric.toUpperCase()} points)`, "p", "p, Holm", "TOST p", "TOST p, Holm", "verdict"].map((t, i) => h("th", { class: i ? "num" : "" }, t)))),
      h(
        "tbody",
        {},
        fam.claims.map((c) =>
          h(
            "tr",
            { "data-b": c.b.label },
            h("td", {}, `${c.a.label} − ${c.b.label}`),
            h("td", { class: "num" }, `${signed(c.difference.mean, "+")} [${signed(c.difference.low)}, ${signed(c.difference.high)}]`),
            h("td", { class: "num", "data-p": "raw" }, pText(c.p)),
            h("td", { class: "num", "data-p": "holm" }, pText(c.p_holm)),
            h("td", { class: "num" }, pText(c.p_equivalence)),
            h("td", { class: "num" }, pText(c.p_equivalence_holm)),
            h("td", { class: "num" }, c.verdict),
          ),
        ),
      ),
    ),
    h("div", { class: "field-hint" }, `One family, Holm's step-down over its ${fam.claims.length} p values (and separately over the TOST p values), α = ${fam.alpha}: as \`avnav study\` reports a study's claims. The sentence above is unadjusted (one claim).`),
  );
}

/** Which config fields set A and B apart: a warning when more than the method does, since the
 * difference then is not the method's alone (40 updates against 5 is not CRFN against concat). */
function configNote(diff: ReturnType<typeof configDiff>): HTMLElement {
  const text = (d: (typeof diff)[number]) => `${d.field} (${d.a} vs ${d.b})`;
  if (!diff.length) return h("p", { id: "config-diff", class: "field-hint" }, "A and B have the same config (bar the seed).");
  const compared = diff.find((d) => d.field === METHOD_FIELD) ?? diff[0];
  const rest = diff.filter((d) => d !== compared);
  return h(
    "div",
    { id: "config-diff", "data-fields": diff.map((d) => d.field).join(",") },
    h("p", { class: "field-hint" }, `A and B differ in ${diff.map(text).join(", ")}.`),
    rest.length
      ? h(
          "p",
          { id: "config-warning", class: "state state-refused", role: "status" },
          h("strong", {}, "Not only the method: "),
          `besides ${compared.field}, A and B differ in ${rest.map(text).join(", ")}; the difference below is not ${compared.field}'s alone.`,
        )
      : null,
  );
}

/** Download buttons for the verdict as a paper cites it: the forest plot and the LaTeX table,
 * of exactly the comparison shown (the same a, b, metric, split and margin). */
export function pairedExports(a: number[], b: number[], metric: string, split: string, margin: number): HTMLElement {
  const query = { a: a.join(","), b: b.join(","), metric, split, margin };
  return h(
    "div",
    { class: "exports", id: "paired-exports" },
    h("span", { class: "exports-label" }, "Export verdict:"),
    h("span", { class: "muted" }, "forest plot"),
    ...["pdf", "svg", "png", "csv"].map((f) => exportLink("paired", f, urls.paired(f, query))),
    h("span", { class: "muted" }, "table"),
    exportLink("paired", "tex", urls.paired("tex", query), "LaTeX"),
  );
}

/** The paired metrics (spl, sr, sna) a cell has no number for: a run of it did not measure it. */
export function unmeasured(cell: TableCell): string[] {
  return (["spl", "sr", "sna"] as const).filter((m) => cell[m === "sr" ? "success" : m] === null);
}

/**
 * A comparison the API refuses (409: the groups share no episode ids, mix datasets, one has no
 * evaluation on the split...): its reason, as the API words it, with nothing to retry.
 */
export function refusal(err: unknown): HTMLElement | null {
  if (!(err instanceof ApiError) || err.status !== 409) return null;
  return h("div", { id: "paired-refusal", class: "state state-refused", role: "status" }, h("strong", {}, "Not comparable: "), err.detail);
}

/** What a test over these seeds can find at all, so that "not significant" is read against
 * it: with few seeds and a wide spread, only a large difference would have shown. */
function sensitivityNote(c: Comparison): HTMLElement {
  const { seed_sd: sd, detectable, power } = c.sensitivity;
  if (sd == null || detectable == null) return h("span", { hidden: true });
  const pct = Math.round(100 * power);
  return h(
    "p",
    { id: "paired-sensitivity", class: "field-hint" },
    `With this spread between seeds (SD ${sd.toFixed(1)} points), ${c.n_a} vs ${c.n_b} seeds find a true ` +
      `difference with ${pct} % power only if it is at least ${detectable.toFixed(1)} points.`,
  );
}

/** A number with a typographic minus (and `plus` before a positive one), one decimal. */
function signed(x: number, plus = ""): string {
  return `${x < 0 ? "−" : plus}${Math.abs(x).toFixed(1)}`;
}
