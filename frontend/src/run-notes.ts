// The run page's tags and notes, the only parts of a run a user edits (PATCH /api/runs/{id}).
// Built once, outside the header that redraws every second, so that typing is never lost.
import { api, ApiError } from "./api";
import { errorText, h } from "./dom";
import type { RunDetail } from "./types";

/** "ablation, réseau ,, x" -> ["ablation", "réseau", "x"] (the API trims and bounds each). */
export function parseTags(text: string): string[] {
  return [...new Set(text.split(",").map((t) => t.trim()).filter(Boolean))];
}

/** What the editor needs of a run: a run page's detail or a runs-table row. */
type Notes = Pick<RunDetail, "id" | "tags" | "notes">;

/**
 * The tags and notes editor of one run. ``ids``: the run page's one editor has element ids
 * (#run-tags, #run-notes, #save-notes, #notes-status); the runs table's, one per row, has only
 * their classes. ``onClose``: a Close button (the runs table's inline editor).
 */
export function notesPanel(run: Notes, onSaved: (fresh: RunDetail) => void, opts: { ids?: boolean; onClose?: () => void } = { ids: true }): HTMLElement {
  const id = (name: string) => (opts.ids ? { id: name } : {});
  const tags = h("input", { ...id("run-tags"), class: "notes-tags", type: "text", value: run.tags.join(", "), placeholder: "ablation, seed-check", "aria-label": `tags of run ${run.id}, comma-separated` }) as HTMLInputElement;
  const notes = h("textarea", { ...id("run-notes"), class: "notes-text", rows: 3, placeholder: "What this run is for, what you saw…", "aria-label": `notes of run ${run.id}` }) as HTMLTextAreaElement;
  notes.value = run.notes;
  const status = h("span", { ...id("notes-status"), class: "field-hint notes-status" });
  const save = h("button", { ...id("save-notes"), class: "btn btn-small notes-save", type: "button" }, "Save");
  let saved = { tags: tags.value, notes: notes.value };
  const edited = () => tags.value !== saved.tags || notes.value !== saved.notes;
  const mark = () => {
    save.disabled = !edited();
    if (edited()) status.textContent = "not saved";
  };
  tags.addEventListener("input", mark);
  notes.addEventListener("input", mark);
  save.addEventListener("click", async () => {
    save.disabled = true;
    status.textContent = "Saving…";
    try {
      const fresh = await api.patchRun(run.id, { tags: parseTags(tags.value), notes: notes.value });
      tags.value = fresh.tags.join(", ");
      saved = { tags: tags.value, notes: fresh.notes };
      status.textContent = "Saved.";
      onSaved(fresh);
    } catch (err) {
      const problem = err instanceof ApiError && err.problems.length ? err.problems.map((p) => `${p.field}: ${p.message}`).join("; ") : errorText(err);
      status.textContent = `Not saved: ${problem}`;
      save.disabled = false;
    }
  });
  save.disabled = true;
  const close = opts.onClose ? h("button", { class: "btn btn-small btn-link notes-close", type: "button", onclick: opts.onClose }, "Close") : null;
  return h(
    "div",
    { class: "notes-panel" },
    h("label", opts.ids ? { for: "run-tags" } : {}, "Tags"),
    tags,
    h("label", opts.ids ? { for: "run-notes" } : {}, "Notes"),
    notes,
    h("div", { class: "notes-actions" }, save, close, status),
  );
}
