// The run page's tags and notes, the only parts of a run a user edits (PATCH /api/runs/{id}).
// Built once, outside the header that redraws every second, so that typing is never lost.
import { api, ApiError } from "./api";
import { errorText, h } from "./dom";
import type { RunDetail } from "./types";

/** "ablation, réseau ,, x" -> ["ablation", "réseau", "x"] (the API trims and bounds each). */
export function parseTags(text: string): string[] {
  return [...new Set(text.split(",").map((t) => t.trim()).filter(Boolean))];
}

export function notesPanel(run: RunDetail, onSaved: (fresh: RunDetail) => void): HTMLElement {
  const tags = h("input", { id: "run-tags", type: "text", value: run.tags.join(", "), placeholder: "ablation, seed-check", "aria-label": "tags, comma-separated" }) as HTMLInputElement;
  const notes = h("textarea", { id: "run-notes", rows: 3, placeholder: "What this run is for, what you saw…", "aria-label": "notes" }) as HTMLTextAreaElement;
  notes.value = run.notes;
  const status = h("span", { class: "field-hint", id: "notes-status" });
  const save = h("button", { class: "btn btn-small", type: "button", id: "save-notes" }, "Save");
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
  return h(
    "div",
    { class: "notes-panel" },
    h("label", { for: "run-tags" }, "Tags"),
    tags,
    h("label", { for: "run-notes" }, "Notes"),
    notes,
    h("div", { class: "notes-actions" }, save, status),
  );
}
