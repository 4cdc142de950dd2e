// The run page's evaluation episodes: a paged table grouped by checkpoint, filtered by split,
// sounds and probe; a click opens the episode (episode-detail.ts).
import { api } from "./api";
import { clear, debounce, empty, errorBox, h, loading } from "./dom";
import { episodeDetail } from "./episode-detail";
import { isExternal } from "./external";
import { int, num, pct } from "./format";
import type { Panel } from "./panel";
import type { Episode, RunDetail } from "./types";

const PAGE = 200;

/** The table's columns: title, cell text and class; a new episode field is one row here. */
const COLUMNS: [string, (ep: Episode) => string, string?][] = [
  ["episode", (ep) => ep.episode_id],
  ["scene", (ep) => ep.scene_id],
  ["sound", (ep) => ep.sound],
  ["success", (ep) => (ep.success >= 0.5 ? "✓" : "✗"), "num"],
  ["SPL %", (ep) => pct(ep.spl), "num"],
  ["SNA %", (ep) => pct(ep.sna), "num"],
  ["steps", (ep) => int(ep.num_steps), "num"],
  ["collisions", (ep) => (ep.collisions == null ? "—" : String(ep.collisions)), "num"],
  ["geodesic m", (ep) => num(ep.geodesic_distance, 1), "num"],
  ["left m", (ep) => num(ep.distance_to_goal, 2), "num"],
];

export interface EpisodesPanel extends Panel {
  /** A new episode came in on the run stream. */
  onLiveEpisode(ep: Episode): void;
}

export function episodesPanel(
  run: RunDetail,
  root: HTMLElement,
  onShow: (ep: Episode, baseline: number | null) => void,
): EpisodesPanel {
  let disposed = false;
  let offset = 0;
  let total = 0;
  let items: Episode[] = [];
  let openedId: number | null = null;

  // A finished run opens on its result: the test episodes of its best val checkpoint (the
  // paper's numbers), not its first, worst val check.
  const onResult = run.status === "finished" && run.result !== null && run.result !== undefined;
  // Newest first: a long run's latest check (or its result) opens, not its first, worst one.
  const filters = { kind: "eval", split: onResult ? "test" : "", sounds: "", blank: onResult ? "none" : "", order: "newest" };
  // A run trained elsewhere numbers its checkpoints and steps its own way (a SoundSpaces
  // checkpoint index, a script's step).
  const external = isExternal(run);
  const stepWord = external ? "step" : "update";
  const tableBox = h("div", { class: "episodes-table" });
  const pager = h("div", { class: "pager" });
  const detail = h("div", { class: "episode-detail" });
  const shown = episodeDetail(run, detail, onShow);
  const open = (ep: Episode) => {
    openedId = ep.id;
    for (const tr of tableBox.querySelectorAll("tr.active")) tr.classList.remove("active");
    tableBox.querySelector(`tr[data-id="${ep.id}"]`)?.classList.add("active");
    shown.open(ep);
  };

  const filter = (key: keyof typeof filters, label: string, options: [string, string][]) => {
    const el = h("select", {
      "aria-label": label,
      class: `episode-filter-${key}`,
      onchange: () => {
        filters[key] = el.value;
        if (key === "kind" && el.value === "train") {
          // Training samples have no evaluation split or probe: the result's filters go.
          filters.split = filters.blank = "";
          for (const k of ["split", "blank"]) {
            const other = root.querySelector<HTMLSelectElement>(`.episode-filter-${k}`);
            if (other) other.value = "";
          }
        }
        offset = 0;
        void load();
      },
    });
    for (const [v, text] of options) el.append(h("option", { value: v, selected: v === filters[key] }, text));
    return el;
  };

  root.append(
    h(
      "div",
      { class: "toolbar" },
      filter("kind", "episodes", [["eval", "evaluation episodes"], ["train", "training samples"]]),
      filter("split", "split", [["", "any split"], ["val", "val"], ["test", "test"]]),
      filter("sounds", "sounds", [["", "heard + unheard"], ["heard", "heard"], ["unheard", "unheard"]]),
      filter("blank", "modality probe", [["", "all inputs"], ["none", "normal (no probe)"], ["audio", "audio blanked"], ["visual", "visual blanked"]]),
      filter("order", "order", [["newest", "newest first"], ["logged", "oldest first"]]),
    ),
    h("div", { class: "episodes-layout" }, h("div", { class: "episodes-left" }, tableBox, pager), detail),
  );

  async function load(): Promise<void> {
    if (!items.length) {
      clear(tableBox);
      tableBox.append(loading("Loading episodes…"));
    }
    try {
      const page = await api.episodes(run.id, { ...filters, limit: PAGE, offset });
      if (disposed) return;
      total = page.total;
      items = page.items;
      render();
    } catch (err) {
      if (disposed) return;
      clear(tableBox);
      tableBox.append(errorBox(err, () => void load()));
    }
  }

  const reloadSoon = debounce(() => void load(), 2000);

  /** The first row in sight and how far below the box's top it is: newest first, a live
   * reload adds rows above it, so the list is put back on that row, not on a scroll offset. */
  function firstInSight(): { id: string; top: number } | null {
    const box = tableBox.getBoundingClientRect();
    for (const tr of tableBox.querySelectorAll<HTMLElement>("tr[data-id]")) {
      const r = tr.getBoundingClientRect();
      if (r.bottom > box.top) return { id: tr.dataset.id ?? "", top: r.top - box.top };
    }
    return null;
  }

  function render(): void {
    const scroll = tableBox.scrollTop; // live reloads must not jump the list
    const anchor = scroll > 0 ? firstInSight() : null;
    clear(tableBox);
    clear(pager);
    if (!items.length) {
      const filtered = filters.split || filters.sounds || filters.blank;
      const what = filters.kind === "train" ? "sampled training episodes" : "evaluation episodes";
      const when = filters.kind === "train" ? "the run logs a sample every few updates" : "they appear after the run evaluates a checkpoint";
      tableBox.append(
        empty(filtered ? `No ${what} match these filters.` : run.status === "finished" ? `This run has no ${what}.` : `No ${what} yet: ${when}.`),
      );
      return;
    }
    const tbody = h("tbody", {});
    let group: string | null = null;
    for (const ep of items) {
      const key = groupKey(ep);
      if (key !== group) {
        group = key;
        const same = items.filter((e) => groupKey(e) === key);
        const mean = (f: "spl" | "success") => same.reduce((a, e) => a + e[f], 0) / same.length;
        tbody.append(
          h(
            "tr",
            { class: "group-row" },
            h(
              "th",
              { colspan: COLUMNS.length, scope: "rowgroup" },
              ep.kind === "train"
                ? `Training episodes sampled at ${stepWord} ${int(ep.update)}`
                : `Checkpoint ${external ? "" : "at update "}${ep.checkpoint_update === null ? "—" : int(ep.checkpoint_update)}`,
              h(
                "span",
                { class: "muted" },
                ep.kind === "train"
                  ? ` · ${ep.sounds} · ${same.length} shown · SPL ${pct(mean("spl"))} · SR ${pct(mean("success"))}`
                  : ` · ${ep.split} · ${ep.sounds}${ep.blank ? ` · ${ep.blank} blanked (${ep.blank_mode ?? "zero"})` : ""} · draw ${ep.draw ?? 0} · ${same.length} shown · SPL ${pct(mean("spl"))} · SR ${pct(mean("success"))}`,
              ),
            ),
          ),
        );
      }
      const tr = h(
        "tr",
        {
          "data-episode-id": ep.episode_id,
          "data-id": ep.id,
          class: "clickable" + (openedId === ep.id ? " active" : ""),
          tabindex: 0,
          title: "open the trajectory",
          onclick: () => open(ep),
          onkeydown: (e: Event) => {
            if ((e as KeyboardEvent).key === "Enter") open(ep);
          },
        },
        ...COLUMNS.map(([, cell, cls]) => h("td", cls ? { class: cls } : {}, cell(ep))),
      );
      tbody.append(tr);
    }
    const head = h(
      "tr",
      {},
      ...COLUMNS.map(([title]) => h("th", { scope: "col" }, title)),
    );
    tableBox.append(h("table", { id: "episodes", class: "data compact" }, h("thead", {}, head), tbody));
    tableBox.scrollTop = scroll;
    const row = anchor && tableBox.querySelector<HTMLElement>(`tr[data-id="${anchor.id}"]`);
    if (anchor && row) tableBox.scrollTop += row.getBoundingClientRect().top - tableBox.getBoundingClientRect().top - anchor.top;
    if (total > PAGE) {
      pager.append(
        h("span", {}, `${int(offset + 1)}–${int(Math.min(total, offset + PAGE))} of ${int(total)}`),
        h("button", { class: "btn btn-small", disabled: offset === 0, onclick: () => ((offset = Math.max(0, offset - PAGE)), void load()) }, "‹ Prev"),
        h("button", { class: "btn btn-small", disabled: offset + PAGE >= total, onclick: () => ((offset += PAGE), void load()) }, "Next ›"),
      );
    } else {
      pager.append(h("span", { class: "muted" }, `${int(total)} episode${total === 1 ? "" : "s"}`));
    }
  }

  void load();
  return {
    onLiveEpisode(ep) {
      // Newest first, a later page holds older rows that do not change: reloading it would
      // only shift it by the rows that came in on page 1.
      if (filters.order === "newest" && offset > 0) return;
      if (ep.kind === filters.kind) reloadSoon(); // training samples too, live as the run trains
    },
    destroy() {
      disposed = true;
      reloadSoon.cancel();
      shown.destroy();
    },
  };
}

/** Episodes of one evaluation (checkpoint, split, sounds, probe and draw), or one sample of
 * training episodes (the update that logged them). */
function groupKey(e: Episode): string {
  if (e.kind === "train") return `train|${e.update}`;
  return `${e.checkpoint_update ?? "—"}|${e.split}|${e.sounds}|${e.blank ?? ""}|${e.blank_mode ?? ""}|${e.draw ?? 0}`;
}
