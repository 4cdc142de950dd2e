// The runs page: one page of runs from the server (filter, search, sort are server-side), kept
// live by the run-list stream, with selection for the compare page and cancel buttons.
import { api, ApiError } from "../api";
import { reportConnection } from "../banners";
import { clear, debounce, empty, errorBox, errorText, h, loading } from "../dom";
import { doneIn, queuedEta, queueSummary } from "../forecast";
import { isExternal, isSource, SOURCE_TEXT, SOURCES, sourceBadge } from "../external";
import { duration, int, num, pct } from "../format";
import { viewHash, type CompareView } from "../compare/view";
import { compareHash, sweepHash } from "../router";
import { notesPanel } from "../run-notes";
import { SseClient } from "../sse";
import { stalledBadge } from "../stalled";
import { STATUSES, TERMINAL, type Queue, type RunForecast, type RunListItem, type RunState, type ShippedStudy } from "../types";

// How often the queue's forecast is asked again: a running run's ETA moves every update, but a
// forecast of hours needs no second-by-second redraw.
const QUEUE_EVERY_MS = 15_000;

const PAGE_SIZES = [50, 100];

// A shipped study opens on its learning curves as a study draws them: val SPL against frames,
// the mean over seeds per method with a 95 % band; and on its claims, as its manifest names
// them (crfn-quick-v1: CRFN against concat and against CRFN w/o FC on unheard sounds, one
// Holm family, docs/STUDY.md), the first of them in the paired panel.
const studyView = (study: ShippedStudy): CompareView => ({
  key: "val/spl", mode: "groups", band: "ci95", axis: "env_steps", smooth: 0, split: "test",
  a: "", b: "", family: [], metric: "spl", margin: 2, claims: study.claims ?? "", sounds: study.sounds ?? "unheard",
}); // prettier-ignore

// Kept across visits, so going to a run and back returns to the same view.
const DEFAULT_VIEW = { status: "", fusion: "", source: "", tag: "", q: "", archived: false, sort: "-id", limit: 50, offset: 0, cols: [] as string[], group: "" as Grouping };
type View = typeof DEFAULT_VIEW;

/** How the list can be grouped: the runs of a sweep, or of a preset, together. */
const GROUPINGS = { "": "no groups", sweep: "group by sweep", preset: "group by preset" } as const;
type Grouping = keyof typeof GROUPINGS;
const isGrouping = (v: string | null): v is Grouping => v !== null && v in GROUPINGS;
// Kept for the session (back from a run page, the list is as it was) and in the URL (a
// filtered list can be bookmarked and shared).
const view: View = { ...DEFAULT_VIEW };

/** The filters, search, sort and page of `params` (#/runs?status=running&tag=x&sort=-best_val_spl). */
export function viewFromParams(params: URLSearchParams): View {
  const offset = Number(params.get("offset") ?? 0);
  return {
    ...DEFAULT_VIEW,
    status: params.get("status") ?? "",
    fusion: params.get("fusion") ?? "",
    source: isSource(params.get("source")) ? (params.get("source") as string) : "",
    tag: params.get("tag") ?? "",
    q: params.get("q") ?? "",
    archived: params.get("archived") === "1",
    sort: params.get("sort") || DEFAULT_VIEW.sort,
    offset: Number.isInteger(offset) && offset > 0 ? offset : 0,
    cols: (params.get("cols") ?? "").split(",").filter(Boolean),
    group: isGrouping(params.get("group")) ? (params.get("group") as Grouping) : "",
  };
}

/** `#/runs?...` with what differs from the defaults. */
export function runsHash(v: View): string {
  const p = new URLSearchParams();
  for (const key of ["status", "fusion", "source", "tag", "q", "sort"] as const) if (v[key] !== DEFAULT_VIEW[key]) p.set(key, v[key]);
  if (v.archived) p.set("archived", "1");
  if (v.offset) p.set("offset", String(v.offset));
  if (v.cols.length) p.set("cols", v.cols.join(","));
  if (v.group) p.set("group", v.group);
  const query = p.toString();
  return query ? `#/runs?${query}` : "#/runs";
}
export const selection = new Set<number>();

interface Column {
  title: string;
  sort?: string;
  /** Direction of the first click: metrics start with the best. */
  desc?: boolean;
  cls?: string;
  tip?: string;
}

const COLUMNS: Column[] = [
  { title: "", cls: "col-select" },
  { title: "ID", sort: "id", desc: true, cls: "num" },
  { title: "Status", sort: "status" },
  { title: "Progress", sort: "progress", desc: true, cls: "col-progress" },
  { title: "FPS", sort: "fps", desc: true, cls: "num", tip: "frames per second" },
  { title: "ETA", cls: "num", tip: "time left: the training updates, val checks and final test and probes still to do, at the rates the run measured; a queued run (~): when it should be done, after the runs ahead of it, timed by the finished runs of its length" },
  { title: "Name", sort: "name" },
  { title: "Fusion", sort: "fusion" },
  { title: "Dataset", sort: "dataset" },
  { title: "Sounds" },
  { title: "Seed", sort: "seed", cls: "num" },
  // (the config columns a user added go here: CONFIG_AT)
  { title: "SPL", sort: "best_val_spl", desc: true, cls: "num", tip: "best val SPL (%)" },
  { title: "SR", sort: "best_val_sr", desc: true, cls: "num", tip: "best val success rate (%)" },
  { title: "SNA", sort: "best_val_sna", desc: true, cls: "num", tip: "best val SNA (%)" },
  { title: "Tags" },
  { title: "", cls: "col-actions" },
];

/** Where the chosen config columns stand: after Seed. */
const CONFIG_AT = COLUMNS.findIndex((c) => c.title === "Seed") + 1;

export function mountRuns(root: HTMLElement, params: URLSearchParams = new URLSearchParams()): () => void {
  let disposed = false;
  if ([...params.keys()].length) Object.assign(view, viewFromParams(params)); // a link wins
  history.replaceState(null, "", runsHash(view));
  let rows = new Map<number, RunListItem>();
  let total = 0;
  let fetchStarted = 0;
  let controller: AbortController | null = null;
  const known = new Set<number>(); // every run id the stream has told us about
  const latest = new Map<number, { state: RunState; at: number }>();
  const cancelling = new Set<number>();
  // Open tag and note editors, one row under their run's: kept while the list redraws.
  const editors = new Map<number, HTMLTableRowElement>();
  // The queue's forecast: each queued run's ETA, and when the whole queue is done.
  let queue: Queue | null = null;
  let forecast = new Map<number, RunForecast>();
  const queueNote = h("span", { class: "muted queue-note", id: "runs-queue", title: "from the running runs' own ETAs and, for each queued run, the finished runs that did the same work" });

  const compareBtn = h("button", { id: "compare-selected", class: "btn btn-primary", onclick: () => goCompare() });
  const clearSel = h("button", { class: "btn btn-link", onclick: () => (selection.clear(), renderSelection(), renderTable()) }, "clear");
  // What the selection can be given: archived (or back), deleted for good after a confirmation.
  const archiveBtn = h("button", { id: "archive-selected", class: "btn", onclick: () => void archiveSelected() });
  const deleteBtn = h("button", { id: "delete-selected", class: "btn btn-danger", onclick: () => void deleteSelected() });
  const body = h("div", { class: "table-wrap" });
  // A shipped study's import, while it runs: above the table, which fills as runs land.
  const importNote = h("div", { id: "import-progress", class: "import-progress", role: "status", hidden: true });
  // Listed by a shipped study's tag: what the runs are and where their answer is (the compare
  // page: Table 1, the paired verdict, the probes), since a new user lands here after the import.
  const studyNote = h("div", { id: "study-note", class: "study-note", hidden: true });
  let studies: ShippedStudy[] = [];
  const pager = h("div", { class: "pager" });

  const q = h("input", {
    type: "search",
    id: "runs-q",
    placeholder: "Search name, preset, dataset, notes…",
    value: view.q,
    "aria-label": "search runs",
    oninput: debounce(() => setView({ q: q.value.trim() }), 300),
  });
  const statusSel = select("filter-status", "status", ["", ...STATUSES], view.status, (v) => setView({ status: v }));
  const fusionSel = select("filter-fusion", "fusion", [""], view.fusion, (v) => setView({ fusion: v }));
  // Where runs come from: trained here, logged by a script (import avnav), or imported.
  const sourceSel = h("select", { id: "filter-source", "aria-label": "source", title: "where the runs come from", onchange: () => setView({ source: sourceSel.value }) }) as HTMLSelectElement;
  for (const v of ["", ...SOURCES]) sourceSel.append(h("option", { value: v, selected: v === view.source }, v ? `${v} (${SOURCE_TEXT[v as (typeof SOURCES)[number]]})` : "any source"));
  const tag = h("input", {
    type: "text",
    id: "filter-tag",
    placeholder: "tag",
    value: view.tag,
    "aria-label": "tag",
    oninput: debounce(() => setView({ tag: tag.value.trim() }), 300),
  });
  // Archived runs are hidden from the list; this shows them (and only them) instead.
  const archived = h("input", {
    type: "checkbox",
    id: "filter-archived",
    checked: view.archived,
    onchange: () => setView({ archived: archived.checked }),
  });
  const archivedToggle = h("label", { title: "list the archived runs instead" }, archived, " archived");
  // Config fields as columns (a sweep's swept fields, say), and the list grouped by sweep.
  const addColumn = h("select", { id: "add-column", "aria-label": "add a config column", onchange: () => {
    const field = addColumn.value;
    addColumn.value = "";
    if (field && !view.cols.includes(field)) setView({ cols: [...view.cols, field], offset: view.offset });
  } }, h("option", { value: "" }, "+ config column…")) as HTMLSelectElement;
  const groupSel = h("select", { id: "group-by", "aria-label": "group the runs", title: "the runs of one sweep (or preset) together, under its name", onchange: () => setView({ group: groupSel.value as Grouping, offset: view.offset }) }) as HTMLSelectElement;
  for (const [value, text] of Object.entries(GROUPINGS)) groupSel.append(h("option", { value, selected: value === view.group }, text));

  root.append(
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, "Runs"),
      h("span", { class: "muted", id: "runs-total" }),
      queueNote,
      h("div", { class: "spacer" }),
      h("a", { class: "btn", href: "#/launch" }, "+ Launch"),
    ),
    h("div", { class: "toolbar" }, q, statusSel, fusionSel, sourceSel, tag, archivedToggle, addColumn, groupSel, h("div", { class: "spacer" }), clearSel, archiveBtn, deleteBtn, compareBtn),
    importNote,
    studyNote,
    body,
    pager,
  );

  // The fusion choices come from the config schema when it answers.
  api
    .configSchema()
    .then((schema) => {
      if (disposed) return;
      for (const field of Object.keys(schema.properties).sort()) addColumn.append(h("option", { value: field, title: schema.properties[field].description ?? "" }, field));
      const values = schema.properties.fusion?.enum as string[] | undefined;
      if (!values) return;
      clear(fusionSel);
      for (const v of ["", ...values]) fusionSel.append(h("option", { value: v, selected: v === view.fusion }, v || "any fusion"));
    })
    .catch(() => undefined);

  function select(id: string, what: string, values: string[], current: string, onChange: (v: string) => void) {
    const el = h("select", { id, "aria-label": what, onchange: () => onChange(el.value) });
    for (const v of values) el.append(h("option", { value: v, selected: v === current }, v || `any ${what}`));
    return el;
  }

  function setView(patch: Partial<View>): void {
    Object.assign(view, patch);
    if (!("offset" in patch)) view.offset = 0;
    history.replaceState(null, "", runsHash(view));
    renderStudyNote();
    void load();
  }

  async function loadStudies(): Promise<void> {
    try {
      studies = await api.shipped();
    } catch {
      return; // no note is no loss: the runs are listed either way
    }
    if (!disposed) renderStudyNote();
  }
  void loadStudies();

  function renderStudyNote(): void {
    const study = studies.find((s) => s.tag === view.tag && s.run_ids.length > 0);
    studyNote.hidden = !study;
    if (!study) return;
    const held = study.run_ids.length;
    clear(studyNote);
    studyNote.append(
      h("strong", {}, `The ${study.title}`),
      held === study.runs
        ? `: ${int(held)} runs shipped with AVNav Lab as result bundles (results only, no checkpoints). `
        : `: ${int(held)} of its ${int(study.runs)} shipped runs are in this database. `,
      "The SPL, SR and SNA listed are each run's best val check; the study scores its test episodes: Table 1 with 95 % intervals, the paired verdict of CRFN against AV-Nav, the curves and the modality probes are on the compare page. ",
      h("a", { class: "btn btn-primary btn-small", id: "study-compare", href: viewHash(study.run_ids, studyView(study)) }, "Compare them"),
      h("span", { class: "muted" }, " The write-up (pre-registration, verdicts, limits): docs/STUDY.md in the repository."),
    );
  }

  const filtered = () => Boolean(view.status || view.fusion || view.source || view.tag || view.q || view.archived);

  async function load(showSpinner = true): Promise<void> {
    controller?.abort();
    const mine = (controller = new AbortController());
    fetchStarted = Date.now();
    if (showSpinner && rows.size === 0) {
      clear(body);
      body.append(loading("Loading runs…"));
    }
    try {
      const page = await api.listRuns(
        {
          status: view.status,
          fusion: view.fusion,
          source: view.source,
          tag: view.tag,
          q: view.q,
          archived: view.archived || undefined,
          sort: view.sort,
          limit: view.limit,
          offset: view.offset,
          fields: view.cols.join(",") || undefined,
        },
        mine.signal,
      );
      if (disposed || mine !== controller) return;
      total = page.total;
      if (page.items.length === 0 && view.offset > 0 && total > 0) {
        // The page emptied (runs removed): step back to the last one.
        view.offset = Math.max(0, Math.floor((total - 1) / view.limit) * view.limit);
        return load(showSpinner);
      }
      rows = new Map(page.items.map((r) => [r.id, overlay(r)]));
      renderTable();
      renderPager();
      void loadQueue();
    } catch (err) {
      if ((err as Error).name === "AbortError" || disposed) return;
      clear(body);
      body.append(errorBox(err, () => void load()));
    }
  }

  // A stream update that arrived while the page was being fetched is newer than the page.
  function overlay(run: RunListItem): RunListItem {
    const seen = latest.get(run.id);
    return seen && seen.at >= fetchStarted ? { ...run, ...seen.state } : run;
  }

  const reload = debounce(() => void load(false), 1000);

  function onStates(states: RunState[], snapshot: boolean): void {
    let membershipChanged = false;
    const now = Date.now();
    if (snapshot) {
      // A (re)connection: the snapshot is the whole list, so anything missing was removed.
      const ids = new Set(states.map((s) => s.id));
      if (known.size && [...known].some((id) => !ids.has(id))) membershipChanged = true;
      known.clear();
    }
    for (const s of states) {
      if (!known.has(s.id)) {
        known.add(s.id);
        if (!snapshot && !rows.has(s.id)) membershipChanged = true;
      }
      latest.set(s.id, { state: s, at: now });
      const row = rows.get(s.id);
      if (!row) continue;
      if (view.status && s.status !== view.status) membershipChanged = true;
      if (TERMINAL.includes(s.status)) cancelling.delete(s.id);
      rows.set(s.id, { ...row, ...s });
      renderRow(s.id);
    }
    if (snapshot && known.size !== total && !filtered()) membershipChanged = true;
    if (membershipChanged) reload();
  }

  const stream = new SseClient({
    url: "/api/events",
    events: {
      runs: (data: RunState[]) => onStates(data, true),
      run: (data: RunState) => onStates([data], false),
      removed: (data: { id: number }) => {
        known.delete(data.id);
        if (rows.has(data.id) || !filtered()) reload();
      },
    },
    onState: reportConnection,
  });

  function sortHeader(col: Column): HTMLElement {
    const th = h("th", { class: col.cls, title: col.tip, scope: "col" });
    if (!col.sort) {
      th.textContent = col.title;
      return th;
    }
    const field = col.sort;
    const active = view.sort === field || view.sort === `-${field}`;
    const desc = view.sort.startsWith("-");
    th.setAttribute("aria-sort", active ? (desc ? "descending" : "ascending") : "none");
    th.append(
      h(
        "button",
        {
          class: "sort" + (active ? " active" : ""),
          "data-sort": field,
          onclick: () => {
            const next = active ? (desc ? field : `-${field}`) : col.desc ? `-${field}` : field;
            setView({ sort: next });
          },
        },
        col.title,
        h("span", { class: "sort-arrow" }, active ? (desc ? "▼" : "▲") : ""),
      ),
    );
    return th;
  }

  function renderTable(): void {
    clear(body);
    const totalEl = document.getElementById("runs-total");
    if (totalEl) totalEl.textContent = `${int(total)} run${total === 1 ? "" : "s"}`;
    if (rows.size === 0) {
      body.append(
        filtered()
          ? empty(
              "No runs match these filters. ",
              h(
                "button",
                {
                  class: "btn btn-small",
                  onclick: () => {
                    q.value = tag.value = statusSel.value = fusionSel.value = sourceSel.value = "";
                    archived.checked = false;
                    setView({ status: "", fusion: "", source: "", tag: "", q: "", archived: false });
                  },
                },
                "Clear filters",
              ),
            )
          : empty("No runs yet — ", h("a", { href: "#/launch" }, "launch one"), shippedOffer()),
      );
      renderSelection();
      return;
    }
    const all = h("input", {
      type: "checkbox",
      class: "select-page",
      "aria-label": "select all runs on this page",
      checked: [...rows.keys()].every((id) => selection.has(id)),
      onchange: (e: Event) => {
        const on = (e.target as HTMLInputElement).checked;
        for (const id of rows.keys()) on ? selection.add(id) : selection.delete(id);
        renderTable();
      },
    });
    const headers = COLUMNS.map(sortHeader);
    headers.splice(CONFIG_AT, 0, ...view.cols.map(configHeader));
    const head = h("tr", {}, ...headers);
    head.firstElementChild!.append(all);
    const tbody = h("tbody", {});
    for (const { key, title, runs } of grouped([...rows.values()], view.group)) {
      if (title !== null) {
        // A sweep's heading links to its page (the metric against its swept fields).
        const heading = view.group === "sweep" && key !== "none" ? h("a", { href: sweepHash(Number(key)), class: "sweep-link" }, title) : title;
        tbody.append(h("tr", { class: "group-row", "data-group-by": view.group, "data-group": key }, h("th", { colspan: headers.length, scope: "rowgroup" }, heading, h("span", { class: "muted" }, ` · ${runs.length} on this page${groupDone(runs)}`))));
      }
      for (const run of runs) {
        tbody.append(rowFor(run));
        const editor = editors.get(run.id);
        if (editor) tbody.append(editor);
      }
    }
    body.append(h("table", { id: "runs", class: "data" }, h("thead", {}, head), tbody));
    renderSelection();
  }

  /** " · done in ~5h 12m" when the group's running and queued runs have a forecast. */
  function groupDone(runs: RunListItem[]): string {
    const ids = runs.filter((r) => r.status === "queued" || r.status === "running").map((r) => r.id);
    const left = doneIn(queue, ids);
    return left === null ? "" : ` · done in ~${duration(left)}`;
  }

  /** On an empty list: the studies shipped with AVNav Lab as result bundles, one click each. */
  function shippedOffer(): HTMLElement {
    const box = h("div", { class: "shipped-offer" });
    api
      .shipped()
      .then((studies) => {
        for (const study of studies.filter((s) => s.imported < s.runs)) {
          const label = `Open the ${study.title}`;
          const btn = h("button", { class: "btn btn-primary", "data-study": study.name }, label) as HTMLButtonElement;
          btn.onclick = async () => {
            btn.disabled = true;
            btn.textContent = "Importing…";
            // The study's runs are written in one transaction (all or none), so the listing's
            // count moves only for runs already in (another tab's import); the note and its
            // spinner stay until the import answers (a whole study takes tens of seconds).
            const say = (imported: number) => {
              clear(importNote);
              importNote.append(h("span", { class: "spinner" }), `Importing the ${study.title}: ${int(imported)} of ${int(study.runs)} runs imported…`);
            };
            say(study.imported);
            importNote.hidden = false;
            const progress = window.setInterval(() => {
              api
                .shipped()
                .then((now) => {
                  const mine = now.find((s) => s.name === study.name);
                  if (mine && !importNote.hidden) say(mine.imported);
                })
                .catch(() => undefined); // a missed count is retried a second later
            }, 1000);
            try {
              const done = await api.importShipped(study.name);
              tag.value = done.tag;
              setView({ tag: done.tag });
              void loadStudies();
            } catch (err) {
              btn.disabled = false;
              btn.textContent = label;
              box.append(errorBox(err));
            } finally {
              window.clearInterval(progress);
              importNote.hidden = true;
            }
          };
          box.append(
            h(
              "p",
              {},
              btn,
              ` ${int(study.runs)} run${study.runs === 1 ? "" : "s"} trained by AVNav Lab and shipped with it as result bundles: `,
              "imported, they are tagged “shipped” (results only, no checkpoints).",
            ),
          );
        }
      })
      .catch(() => undefined); // no offer is no loss: the empty list still says how to start
    return box;
  }

  async function loadQueue(): Promise<void> {
    try {
      const fresh = await api.queue();
      if (disposed) return;
      queue = fresh;
      forecast = new Map(fresh.runs.map((r) => [r.id, r]));
      const line = queueSummary(fresh);
      queueNote.textContent = line ? `· ${line}` : "";
      // Only queued runs' cells and the group titles change with it (running runs carry their own ETA).
      if (view.group) renderTable();
      else for (const run of rows.values()) if (run.status === "queued") renderRow(run.id);
    } catch {
      // A forecast missed is asked again in a moment; the list itself reports the connection.
    }
  }
  // Asked again only while it can have changed: a run on the page or in the queue is running
  // or waiting, and someone can see the page (a submitted run reloads the list, and with it this).
  const queueTimer = window.setInterval(() => {
    const active = [...rows.values()].some((r) => r.status === "queued" || r.status === "running");
    if (!document.hidden && (active || queue?.runs.length)) void loadQueue();
  }, QUEUE_EVERY_MS);

  function etaCell(run: RunListItem): HTMLElement {
    if (run.status === "running") return h("td", { class: "num" }, duration(run.eta_seconds));
    if (run.status !== "queued") return h("td", { class: "num" }, "—");
    const { text, tip } = queuedEta(forecast.get(run.id));
    return h("td", { class: "num eta-queued", title: tip }, text);
  }

  function renderRow(id: number): void {
    const old = body.querySelector(`tr[data-run-id="${id}"]`);
    const run = rows.get(id);
    if (old && run) old.replaceWith(rowFor(run));
  }

  /** A config column's header: its field name, and × to remove it. */
  function configHeader(field: string): HTMLElement {
    const remove = h("button", { class: "col-remove", type: "button", title: `remove the ${field} column`, onclick: () => setView({ cols: view.cols.filter((c) => c !== field), offset: view.offset }) }, "×");
    return h("th", { scope: "col", class: "col-config", "data-field": field }, field, remove);
  }

  function rowFor(run: RunListItem): HTMLTableRowElement {
    const progress = Math.max(0, Math.min(1, run.progress || 0));
    const canCancel = run.status === "queued" || run.status === "running";
    const isCancelling = cancelling.has(run.id);
    const cells = [
      h(
        "td",
        { class: "col-select" },
        h("input", {
          type: "checkbox",
          class: "select-run",
          value: run.id,
          "aria-label": `select run ${run.id}`,
          checked: selection.has(run.id),
          onchange: (e: Event) => {
            (e.target as HTMLInputElement).checked ? selection.add(run.id) : selection.delete(run.id);
            (e.target as HTMLElement).closest("tr")?.classList.toggle("selected", selection.has(run.id));
            renderSelection();
          },
        }),
      ),
      h("td", { class: "num" }, h("a", { href: `#/run/${run.id}` }, String(run.id))),
      h("td", { class: "status" }, h("span", { class: `badge status-${run.status}` }, run.status), stalledBadge(run)),
      h(
        "td",
        { class: "col-progress" },
        // A run trained elsewhere: its script alone knows how long it trains; the last step it
        // logged instead of a bar.
        isExternal(run)
          ? h("span", { class: "muted external-step", title: "the last step it logged (its own count)" }, `step ${int(run.update)}`)
          : h(
            "div",
            {
              class: `progress progress-${run.status}`,
              role: "progressbar",
              "aria-valuemin": 0,
              "aria-valuemax": 100,
              "aria-valuenow": Math.round(progress * 100),
              title: `update ${int(run.update)} of ${int(run.num_updates)}${run.status === "running" && run.phase ? ` · ${run.phase}` : ""}`,
            },
            h("div", { class: "progress-fill", style: `width:${(progress * 100).toFixed(1)}%` }),
            h("span", { class: "progress-text" }, `${Math.round(progress * 100)}%`),
          ),
        !isExternal(run) && run.status === "running" && run.phase && run.phase !== "training" ? h("div", { class: "run-phase" }, run.phase) : null,
      ),
      h("td", { class: "num" }, run.status === "running" || run.fps ? num(run.fps, 0) : "—"),
      etaCell(run),
      h(
        "td",
        { class: "name" },
        h("a", { href: `#/run/${run.id}`, title: run.preset ?? "" }, run.name || `run ${run.id}`),
        // Runs trained elsewhere say where from; the worker's own need no badge.
        run.source && run.source !== "worker" ? [" ", sourceBadge(run.source)] : null,
      ),
      h("td", {}, run.fusion || "—"),
      h("td", {}, run.dataset || "—"),
      h("td", {}, run.sounds || "—"),
      h("td", { class: "num" }, String(run.seed)),
      h("td", { class: "num" }, pct(run.best_val_spl)),
      h("td", { class: "num" }, pct(run.best_val_sr)),
      h("td", { class: "num" }, pct(run.best_val_sna)),
      h(
        "td",
        { class: "tags" },
        ...run.tags.map((t) => h("button", { class: "tag", title: `show runs tagged ${t}`, onclick: () => ((tag.value = t), setView({ tag: t })) }, t)),
        // Its notes, if any, are the pencil's tooltip (and make it stand out).
        h("button", { class: "tag-edit" + (run.notes ? " has-notes" : ""), type: "button", "aria-label": `edit the tags and notes of run ${run.id}`, "aria-expanded": editors.has(run.id) ? "true" : "false", title: run.notes ? `notes: ${run.notes}` : "edit tags and notes", onclick: () => toggleEditor(run.id) }, "✎"),
      ),
      h(
        "td",
        { class: "col-actions" },
        canCancel
          ? h(
              "button",
              {
                class: "btn btn-small btn-danger cancel",
                disabled: isCancelling,
                title: run.status === "running" ? "its worker checkpoints and stops it" : "remove it from the queue",
                onclick: () => void cancel(run.id),
              },
              isCancelling ? "Cancelling…" : "Cancel",
            )
          : null,
      ),
    ];
    cells.splice(CONFIG_AT, 0, ...view.cols.map((f) => h("td", { class: "col-config", "data-field": f }, configText(run.fields?.[f]))));
    return h("tr", { "data-run-id": run.id, class: selection.has(run.id) ? "selected" : "" }, ...cells);
  }

  /** Opens (or closes) the inline tags and notes editor of run ``id``, under its row. */
  function toggleEditor(id: number): void {
    const close = () => {
      editors.get(id)?.remove();
      editors.delete(id);
      renderRow(id);
    };
    const run = rows.get(id);
    if (editors.has(id) || !run) return close();
    const panel = notesPanel(
      run,
      (fresh) => {
        const row = rows.get(id);
        if (row) rows.set(id, { ...row, tags: fresh.tags, notes: fresh.notes });
        close();
      },
      { onClose: close },
    );
    const editor = h("tr", { class: "edit-row", "data-edit-for": id }, h("td", { colspan: COLUMNS.length + view.cols.length }, panel)) as HTMLTableRowElement;
    editors.set(id, editor);
    body.querySelector(`tr[data-run-id="${id}"]`)?.after(editor);
    renderRow(id);
    editor.querySelector<HTMLInputElement>(".notes-tags")?.focus();
  }

  async function cancel(id: number): Promise<void> {
    cancelling.add(id);
    renderRow(id);
    try {
      const detail = await api.cancel(id);
      if (disposed) return;
      const row = rows.get(id);
      if (row) rows.set(id, { ...row, ...detail });
      if (TERMINAL.includes(detail.status) || !detail.cancel_requested) cancelling.delete(id);
      renderRow(id);
    } catch (err) {
      cancelling.delete(id);
      renderRow(id);
      alertError(err instanceof ApiError && err.status === 401 ? "this server needs its token (top right)" : errorText(err));
    }
  }

  function alertError(text: string): void {
    const note = h("div", { class: "state state-error toast", role: "alert" }, text);
    root.prepend(note);
    setTimeout(() => note.remove(), 6000);
  }

  function renderSelection(): void {
    const n = selection.size;
    const runs = `${n} run${n === 1 ? "" : "s"}`;
    compareBtn.textContent = n ? `Compare ${runs}` : "Compare";
    compareBtn.disabled = n === 0;
    clearSel.hidden = archiveBtn.hidden = deleteBtn.hidden = n === 0;
    archiveBtn.textContent = `${view.archived ? "Unarchive" : "Archive"} ${runs}`;
    archiveBtn.title = view.archived ? "show them in the list again" : "hide them from the list; nothing they logged is touched";
    deleteBtn.textContent = `Delete ${runs}…`;
  }

  /** ``act`` on each selected run in turn; those it fails for stay selected, with why. */
  async function eachSelected(act: (id: number) => Promise<unknown>): Promise<void> {
    const failed: string[] = [];
    for (const id of [...selection].sort((a, b) => a - b)) {
      try {
        await act(id);
        selection.delete(id);
      } catch (err) {
        failed.push(`#${id}: ${err instanceof ApiError && err.status === 401 ? "this server needs its token (top right)" : errorText(err)}`);
      }
    }
    if (disposed) return;
    if (failed.length) alertError(`Not done for ${failed.join("; ")}`);
    renderSelection();
    void load(false);
  }

  async function archiveSelected(): Promise<void> {
    await eachSelected((id) => api.archive(id, view.archived));
  }

  async function deleteSelected(): Promise<void> {
    const ids = [...selection].sort((a, b) => a - b);
    const what = ids.length === 1 ? `run #${ids[0]}` : `${ids.length} runs (${ids.map((i) => `#${i}`).join(", ")})`;
    if (!window.confirm(`Delete ${what} for good: curves, episodes, checkpoints and run folders? (Archive only hides a run; queued and running runs are not deleted.)`)) return;
    await eachSelected((id) => api.deleteRun(id));
  }

  function renderPager(): void {
    clear(pager);
    if (total === 0) return;
    const from = view.offset + 1;
    const to = Math.min(total, view.offset + view.limit);
    const size = h("select", { "aria-label": "runs per page", onchange: () => setView({ limit: Number(size.value) }) });
    for (const n of PAGE_SIZES) size.append(h("option", { value: n, selected: n === view.limit }, `${n} per page`));
    pager.append(
      h("span", {}, `${int(from)}–${int(to)} of ${int(total)}`),
      h("button", { class: "btn btn-small", disabled: view.offset === 0, onclick: () => setView({ offset: 0 }) }, "« First"),
      h("button", { class: "btn btn-small", disabled: view.offset === 0, onclick: () => setView({ offset: Math.max(0, view.offset - view.limit) }) }, "‹ Prev"),
      h("button", { class: "btn btn-small", disabled: to >= total, onclick: () => setView({ offset: view.offset + view.limit }) }, "Next ›"),
      size,
    );
  }

  function goCompare(): void {
    if (selection.size) location.hash = compareHash([...selection].sort((a, b) => a - b));
  }

  renderSelection();
  void load();
  return () => {
    disposed = true;
    controller?.abort();
    reload.cancel();
    window.clearInterval(queueTimer);
    stream.close();
  };
}

/**
 * The runs of a page in groups, in order of first appearance: by sweep ("Sweep #2", "Not in a
 * sweep") or preset; no grouping is one group without a title.
 */
export function grouped(runs: RunListItem[], by: Grouping): { key: string; title: string | null; runs: RunListItem[] }[] {
  if (!by) return [{ key: "", title: null, runs }];
  const groups = new Map<string, RunListItem[]>();
  const keyOf = (r: RunListItem) => String((by === "sweep" ? r.sweep_id : r.preset) ?? "none");
  for (const run of runs) groups.set(keyOf(run), [...(groups.get(keyOf(run)) ?? []), run]);
  const title = (key: string) =>
    by === "sweep" ? (key === "none" ? "Not in a sweep" : `Sweep #${key}`) : key === "none" ? "No preset (a config of its own)" : `Preset ${key}`;
  return [...groups].map(([key, members]) => ({ key, title: title(key), runs: members }));
}

function configText(value: unknown): string {
  if (value === undefined || value === null) return "—";
  return typeof value === "object" ? JSON.stringify(value) : String(value);
}
