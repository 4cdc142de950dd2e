// The launch page: a preset, the RunConfig form on top of it, seeds and a sweep grid; the
// server counts (dry run) and validates before anything is queued.
import { api, ApiError } from "../api";
import { clear, debounce, errorBox, errorText, h, loading } from "../dom";
import { duration, int } from "../format";
import { fieldControl, parseValues, setFieldError, type FieldControl } from "../schema-form";
import { sweepEstimateText } from "../forecast";
import type { ConfigSchema, Preset, Problem, SweepEstimate, SweepPreset } from "../types";

// The paper's experiments first (docs/API.md: "the paper's tables first").
const GROUP_ORDER = ["Table 1", "w/o fusion controller", "beta_init"];
const FRAMES_PER_SECOND = 100; // a rough per-run rate for the estimate
const COST_FIELDS = ["num_updates", "num_envs", "rollout_steps"] as const;

/** The API refused the form's values: a field's own rule (422) or fields that do not go together,
 * a sweep too large, data outside AVNAV_DATA (409); either names the fields it can. */
function refused(err: unknown): err is ApiError {
  return err instanceof ApiError && (err.status === 422 || err.status === 409);
}

export function orderGroups(presets: Preset[]): [string, Preset[]][] {
  const groups = new Map<string, Preset[]>();
  for (const p of presets) {
    if (!groups.has(p.group)) groups.set(p.group, []);
    groups.get(p.group)!.push(p);
  }
  const rank = (g: string) => {
    const i = GROUP_ORDER.findIndex((prefix) => g.startsWith(prefix));
    return i < 0 ? GROUP_ORDER.length : i;
  };
  // Array.sort is stable: within a rank, the server's order stays.
  return [...groups.entries()].sort((a, b) => rank(a[0]) - rank(b[0]));
}

interface GridRow {
  row: HTMLElement;
  field: HTMLSelectElement;
  values: HTMLInputElement;
}

export function mountLaunch(root: HTMLElement): () => void {
  let disposed = false;
  root.append(h("div", { class: "page-head" }, h("h1", {}, "Launch runs")));
  const holder = h("div", {}, loading("Loading the config schema and presets…"));
  root.append(holder);

  const start = () => {
    clear(holder);
    holder.append(loading("Loading the config schema and presets…"));
    Promise.all([api.configSchema(), api.presets(), api.sweepPresets()])
      .then(([schema, presets, sweepPresets]) => {
        if (disposed) return;
        clear(holder);
        build(holder, schema, presets, () => disposed, sweepPresets);
      })
      .catch((err) => {
        if (disposed) return;
        clear(holder);
        holder.append(errorBox(err, start));
      });
  };
  start();
  return () => {
    disposed = true;
  };
}

function build(root: HTMLElement, schema: ConfigSchema, presets: Preset[], isDisposed: () => boolean, sweepPresets: SweepPreset[] = []): void {
  const props = schema.properties;
  const names = Object.keys(props);
  const byName = new Map(presets.map((p) => [p.name, p]));
  const datasets = [...new Set(presets.map((p) => p.config.dataset).filter((d): d is string => typeof d === "string"))];
  let prefilled: Record<string, unknown> = {};
  let planned: number | null = null;
  // The last dry run's measure, from the finished runs here (undefined: being asked; null: none).
  let measured: SweepEstimate | null | undefined = undefined;
  let countSeq = 0;
  let submitting = false;

  const changed = () => {
    clearProblems();
    markSwept();
    measured = undefined; // the last dry run's measure was of another config
    renderEstimate();
    recount();
  };

  // --- preset
  const presetSel = h("select", { id: "preset", name: "preset", onchange: () => applyPreset() });
  presetSel.append(h("option", { value: "" }, "— none: RunConfig defaults —"));
  for (const [group, items] of orderGroups(presets)) {
    const og = h("optgroup", { label: group });
    for (const p of items) og.append(h("option", { value: p.name }, `${p.label} — ${p.name}`));
    presetSel.append(og);
  }
  const first = orderGroups(presets)[0]?.[1][0];
  if (first) presetSel.value = first.name;
  const presetInfo = h("div", { class: "field-hint", id: "preset-info" });
  const presetRow = h(
    "div",
    { class: "field field-wide", "data-field": "preset" },
    h("label", { for: "preset", class: "field-label" }, "Preset"),
    presetSel,
    presetInfo,
    h("div", { class: "field-error", hidden: true }),
  );

  // --- config fields
  const controls = new Map<string, FieldControl>();
  for (const name of names) {
    controls.set(name, fieldControl(name, props[name], changed, name === "dataset" ? datasets : []));
  }

  // --- seeds, name, tags
  const seeds = h("input", { id: "seeds", name: "seeds", type: "number", min: 1, max: 1000, step: 1, value: "1", oninput: changed });
  const seedsRow = topRow("seeds", "Seeds", seeds, "runs per config: seed, seed+1, …");
  const runName = h("input", { id: "run-name", name: "run-name", type: "text", placeholder: "(from the preset)", oninput: changed });
  const nameRow = topRow("name", "Name", runName, "optional");
  const tags = h("input", { id: "run-tags", name: "run-tags", type: "text", placeholder: "e.g. table1, ablation", oninput: changed });
  const tagsRow = topRow("tags", "Tags", tags, "comma-separated");

  // --- sweep grid
  const gridRows: GridRow[] = [];
  const gridList = h("div", { class: "grid-rows" });
  const addRow = h("button", { type: "button", id: "add-grid-row", class: "btn btn-small", onclick: () => addGridRow() }, "+ Add grid row");
  function addGridRow(field = "", values = ""): void {
    const sel = h("select", { class: "grid-field", "aria-label": "grid field", onchange: changed });
    sel.append(h("option", { value: "" }, "— field —"));
    for (const n of names) sel.append(h("option", { value: n }, n));
    sel.value = field;
    const vals = h("input", { class: "grid-values", type: "text", placeholder: "comma-separated, e.g. 0.1, 0.2, 0.3", "aria-label": "grid values", value: values, oninput: changed });
    const gr: GridRow = { row: h("div", { class: "grid-row" }), field: sel, values: vals };
    const remove = h(
      "button",
      {
        type: "button",
        class: "btn btn-small btn-link grid-remove",
        "aria-label": "remove grid row",
        onclick: () => {
          gridRows.splice(gridRows.indexOf(gr), 1);
          gr.row.remove();
          changed();
        },
      },
      "✕",
    );
    gr.row.append(h("div", { class: "grid-inputs" }, sel, vals, remove), h("div", { class: "field-error", hidden: true }));
    gridRows.push(gr);
    gridList.append(gr.row);
    changed();
  }

  // --- a named sweep (the paper's beta_init ablation): fills the preset, the grid and seeds
  const sweepPresetSel = h("select", { id: "sweep-preset", "aria-label": "sweep preset", onchange: () => applySweepPreset() });
  sweepPresetSel.append(h("option", { value: "" }, "— a sweep preset… —"));
  for (const p of sweepPresets) sweepPresetSel.append(h("option", { value: p.name }, `${p.label} — ${p.name}`));
  const sweepPresetRow = sweepPresets.length ? topRow("sweep-preset", "Sweep preset", sweepPresetSel, "sets the preset, the grid rows and the seeds; change any of them after") : null;
  function applySweepPreset(): void {
    const p = sweepPresets.find((s) => s.name === sweepPresetSel.value);
    if (!p) return;
    presetSel.value = p.preset;
    applyPreset();
    for (const gr of gridRows.splice(0)) gr.row.remove();
    for (const [field, values] of Object.entries(p.grid)) addGridRow(field, values.map((v) => (typeof v === "string" ? v : JSON.stringify(v))).join(", "));
    seeds.value = String(p.seeds);
    if (!runName.value.trim()) runName.value = p.name;
    changed();
  }

  // --- summary and submit
  const count = h("div", { id: "run-count", class: "run-count", "aria-live": "polite" }, "…");
  const estimate = h("div", { id: "estimate", class: "field-hint" });
  const general = h("div", { class: "form-errors", role: "alert", hidden: true });
  const launch = h("button", { type: "submit", id: "launch", class: "btn btn-primary btn-large" }, "Queue");

  const form = h(
    "form",
    {
      class: "launch",
      novalidate: true,
      onsubmit: (e: Event) => {
        e.preventDefault();
        void submit();
      },
    },
    h(
      "div",
      { class: "launch-main" },
      h("section", { class: "card" }, h("h2", {}, "Preset"), presetRow),
      ...configSections([...controls.values()], schema.sections ?? []),
    ),
    h(
      "aside",
      { class: "launch-side" },
      h(
        "section",
        { class: "card sticky" },
        h("h2", {}, "Queue"),
        seedsRow,
        nameRow,
        tagsRow,
        h("h3", {}, "Sweep grid"),
        h("div", { class: "field-hint" }, "Every combination of the rows' values, times the seeds."),
        sweepPresetRow,
        gridList,
        addRow,
        h("div", { class: "summary" }, count, estimate),
        general,
        launch,
      ),
    ),
  );
  root.append(form);

  function topRow(field: string, label: string, input: HTMLElement, hint: string): HTMLElement {
    return h(
      "div",
      { class: "field", "data-field": field },
      h("label", { for: input.id, class: "field-label" }, label),
      input,
      h("div", { class: "field-hint" }, hint),
      h("div", { class: "field-error", hidden: true }),
    );
  }

  // A field in the grid takes the grid's values: say so on its form row.
  function markSwept(): void {
    const swept = new Set(gridRows.map((g) => g.field.value).filter(Boolean));
    for (const [name, c] of controls) c.row.classList.toggle("swept", swept.has(name));
  }

  function applyPreset(): void {
    const preset = byName.get(presetSel.value);
    presetInfo.textContent = preset ? `${preset.group} · ${preset.label}` : "Every field at its RunConfig default.";
    prefilled = {};
    for (const name of names) prefilled[name] = props[name].default;
    Object.assign(prefilled, preset?.config ?? {});
    for (const [name, c] of controls) {
      c.set(prefilled[name]);
      c.row.classList.remove("changed");
    }
    changed();
  }

  // Only what differs from the preset goes in `config`, so the preset stays the source.
  function overrides(): Record<string, unknown> {
    const out: Record<string, unknown> = {};
    for (const [name, c] of controls) {
      const v = c.get();
      const differs = v !== undefined && JSON.stringify(v) !== JSON.stringify(prefilled[name]);
      c.row.classList.toggle("changed", differs);
      if (differs) out[name] = v;
    }
    return out;
  }

  function grid(): { grid: Record<string, unknown[]>; problems: Problem[] } {
    const out: Record<string, unknown[]> = {};
    const problems: Problem[] = [];
    for (const gr of gridRows) {
      const field = gr.field.value;
      if (!field) {
        if (gr.values.value.trim()) problems.push({ field: `gridrow:${gridRows.indexOf(gr)}`, message: "choose a field" });
        continue;
      }
      const values = parseValues(gr.values.value, props[field]);
      if (!values.length) problems.push({ field: `grid.${field}`, message: "give comma-separated values" });
      else if (field in out) problems.push({ field: `grid.${field}`, message: "this field is already in the grid" });
      else out[field] = values;
    }
    return { grid: out, problems };
  }

  function body(dryRun: boolean) {
    const g = grid();
    const seedText = seeds.value.trim();
    const seedsValue = seedText === "" ? 1 : Number(seedText);
    const tagList = tags.value
      .split(",")
      .map((t) => t.trim())
      .filter(Boolean);
    return {
      payload: {
        preset: presetSel.value || null,
        config: overrides(),
        seeds: Number.isFinite(seedsValue) ? seedsValue : seedText,
        name: runName.value.trim() || null,
        tags: tagList,
        ...(dryRun || Object.keys(g.grid).length ? { grid: g.grid } : {}),
        ...(dryRun ? { dry_run: true } : {}),
      },
      problems: g.problems,
      hasGrid: Object.keys(g.grid).length > 0,
    };
  }

  const recount = debounce(async () => {
    const seq = ++countSeq;
    const { payload, problems } = body(true);
    if (problems.length) {
      showProblems(problems);
      setCount(null, "Fix the grid rows to see how many runs");
      return;
    }
    try {
      const out = await api.sweep(payload);
      if (seq !== countSeq || isDisposed()) return;
      measured = out.estimate;
      setCount(out.planned);
    } catch (err) {
      if (seq !== countSeq || isDisposed()) return;
      if (refused(err)) {
        showProblems(err.problems, err.detail);
        setCount(null, "Fix the errors to see how many runs will be queued");
      } else {
        setCount(null, `Cannot count the runs: ${errorText(err)}`);
      }
    }
  }, 350);

  function setCount(n: number | null, text?: string): void {
    planned = n;
    if (n === null) measured = null; // no dry run answered: nothing measured
    count.classList.toggle("muted", n === null);
    count.textContent = n === null ? (text ?? "…") : `${int(n)} run${n === 1 ? "" : "s"} will be queued`;
    launch.textContent = n === null ? "Queue" : `Queue ${int(n)} run${n === 1 ? "" : "s"}`;
    launch.disabled = submitting;
    renderEstimate();
  }

  // Frames per run are num_updates x num_envs x rollout_steps; over a grid the total is the
  // product of each factor's sum (the grid is a cartesian product) times the other axes.
  function renderEstimate(): void {
    const { grid: g } = grid();
    const seedN = Math.max(1, Math.floor(Number(seeds.value) || 1));
    let total = seedN;
    let perRun = 1;
    for (const f of COST_FIELDS) {
      const base = Number(controls.get(f)?.get() ?? props[f]?.default ?? 0);
      const values = (g[f] ?? [base]).map(Number).filter(Number.isFinite);
      total *= values.reduce((a, b) => a + b, 0);
      perRun *= Math.max(...values, 0);
    }
    for (const [f, values] of Object.entries(g)) if (!COST_FIELDS.includes(f as (typeof COST_FIELDS)[number])) total *= values.length;
    if (!Number.isFinite(total) || total <= 0) {
      estimate.textContent = "";
      return;
    }
    const runs = planned ?? null;
    if (measured === undefined) {
      estimate.textContent = "Estimating how long they take…";
      return;
    }
    const known = measured && runs ? sweepEstimateText(measured, runs) : null;
    if (known) {
      estimate.textContent = known;
      return;
    }
    const longest = perRun / FRAMES_PER_SECOND;
    estimate.textContent =
      `Rough estimate: ${int(perRun)} frames ≈ ${duration(longest)} per run` +
      (runs && runs > 1 ? `, ≈ ${duration(total / FRAMES_PER_SECOND)} of compute for all ${int(runs)}` : "") +
      ` (assumes ~${FRAMES_PER_SECOND} frames/s per run, no evaluations${measured?.timed === 0 ? "; no finished run here did this work to measure it by" : ""}).`;
  }

  // --- problems: next to their field when we can tell which one
  function rowsFor(field: string): Element[] {
    if (field.startsWith("gridrow:")) return [gridRows[Number(field.slice(8))]?.row].filter(Boolean) as Element[];
    const parts = field.split(".");
    if (parts[0] === "body") parts.shift();
    if (parts[0] === "grid" || parts[0] === "sweep") {
      const name = parts[1];
      return gridRows.filter((g) => g.field.value === name).map((g) => g.row);
    }
    if (parts[0] === "config") parts.shift();
    const name = parts[0];
    if (name === "seeds") return [seedsRow];
    if (name === "name") return [nameRow];
    if (name === "tags") return [tagsRow];
    if (name === "preset") return [presetRow];
    const control = controls.get(name);
    if (!control) return [];
    // A swept field's values come from the grid (it overrides the form): the grid row is wrong.
    const swept = gridRows.filter((g) => g.field.value === name).map((g) => g.row);
    return swept.length ? swept : [control.row];
  }

  function showProblems(problems: Problem[], detail?: string): void {
    clearProblems();
    const unplaced: string[] = [];
    for (const p of problems) {
      const rows = rowsFor(p.field);
      if (!rows.length) unplaced.push(p.field && p.field !== "body" && p.field !== "config" ? `${p.field}: ${p.message}` : p.message);
      for (const row of rows) {
        const slot = row.querySelector(".field-error");
        const before = slot && !(slot as HTMLElement).hidden ? slot.textContent + "; " : "";
        setFieldError(row, before + p.message);
      }
    }
    if (!problems.length && detail) unplaced.push(detail);
    if (unplaced.length) {
      general.hidden = false;
      general.append(...unplaced.map((t) => h("div", {}, t)));
    }
    const firstBad = root.querySelector<HTMLElement>(".field.invalid, .grid-row.invalid");
    firstBad?.classList.add("first-invalid");
  }

  function clearProblems(): void {
    for (const row of root.querySelectorAll(".field, .grid-row")) setFieldError(row, null);
    clear(general);
    general.hidden = true;
  }

  async function submit(): Promise<void> {
    if (submitting) return;
    recount.cancel();
    countSeq++; // a dry run still in flight must not overwrite what the submit shows
    const { payload, problems, hasGrid } = body(false);
    if (problems.length) {
      showProblems(problems);
      return;
    }
    submitting = true;
    launch.disabled = true;
    launch.textContent = "Queueing…";
    try {
      // No grid: a plain POST /api/runs (`payload` then has no grid key).
      if (hasGrid) await api.sweep({ ...payload, dry_run: false });
      else await api.createRuns(payload);
      if (isDisposed()) return;
      location.hash = "#/runs";
    } catch (err) {
      if (isDisposed()) return;
      submitting = false;
      if (refused(err)) setCount(null, "Fix the errors to see how many runs will be queued");
      else setCount(planned);
      if (refused(err)) showProblems(err.problems, err.detail);
      else if (err instanceof ApiError && err.status === 401) showProblems([], "This server needs its token: paste it in the top bar.");
      else showProblems([], errorText(err));
      root.querySelector(".invalid, .form-errors:not([hidden])")?.scrollIntoView({ block: "center", behavior: "smooth" });
    }
  }

  applyPreset();
}

/** One card per RunConfig section (environment, model, PPO, ...), in the schema's order. */
function configSections(controls: FieldControl[], order: string[]): HTMLElement[] {
  const sections = new Map<string, FieldControl[]>(order.map((name) => [name, []]));
  for (const c of controls) {
    const name = c.prop.section ?? "other";
    sections.set(name, [...(sections.get(name) ?? []), c]);
  }
  return [...sections].filter(([, members]) => members.length).map(([name, members]) =>
    h(
      "section",
      { class: "card config-section", "data-section": name },
      h("h2", {}, name === "PPO" ? name : name[0].toUpperCase() + name.slice(1)),
      h("div", { class: "fields" }, ...members.map((c) => c.row)),
    ),
  );
}
