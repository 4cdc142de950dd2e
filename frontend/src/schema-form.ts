// Form fields generated from the RunConfig JSON schema (GET /api/config/schema).
import { h } from "./dom";
import type { SchemaProperty } from "./types";

export interface FieldControl {
  name: string;
  prop: SchemaProperty;
  row: HTMLElement;
  input: HTMLInputElement | HTMLSelectElement;
  get(): unknown;
  set(value: unknown): void;
}

export function kindOf(prop: SchemaProperty): "enum" | "boolean" | "integer" | "number" | "string" {
  if (prop.enum) return "enum";
  if (prop.type === "boolean") return "boolean";
  if (prop.type === "integer") return "integer";
  if (prop.type === "number") return "number";
  return "string";
}

function rangeText(prop: SchemaProperty): string {
  const lo = prop.exclusiveMinimum !== undefined ? `> ${prop.exclusiveMinimum}` : prop.minimum !== undefined ? `≥ ${prop.minimum}` : "";
  const hi = prop.exclusiveMaximum !== undefined ? `< ${prop.exclusiveMaximum}` : prop.maximum !== undefined ? `≤ ${prop.maximum}` : "";
  return [lo, hi].filter(Boolean).join(", ");
}

/**
 * A row `div.field[data-field=name]` with its label, input (`name=name`), hint and an empty
 * `.field-error` slot. `suggestions` become a datalist for free-text fields.
 */
export function fieldControl(name: string, prop: SchemaProperty, onChange: () => void, suggestions: string[] = []): FieldControl {
  const id = `f-${name}`;
  const kind = kindOf(prop);
  let input: HTMLInputElement | HTMLSelectElement;
  let extra: HTMLElement | null = null;
  if (kind === "enum") {
    const sel = h("select", { id, name });
    for (const v of prop.enum!) sel.append(h("option", { value: String(v) }, String(v)));
    input = sel;
  } else if (kind === "boolean") {
    input = h("input", { id, name, type: "checkbox" });
  } else if (kind === "integer" || kind === "number") {
    input = h("input", {
      id,
      name,
      type: "number",
      // No HTML range checks (the form is novalidate): the server's message names the field.
      min: prop.minimum ?? prop.exclusiveMinimum,
      max: prop.maximum ?? prop.exclusiveMaximum,
      step: kind === "integer" ? 1 : "any",
      inputmode: kind === "integer" ? "numeric" : "decimal",
    });
  } else {
    input = h("input", { id, name, type: "text", autocomplete: "off" });
    if (suggestions.length) {
      const listId = `${id}-options`;
      input.setAttribute("list", listId);
      extra = h("datalist", { id: listId }, ...suggestions.map((s) => h("option", { value: s })));
    }
  }
  input.addEventListener(kind === "boolean" || kind === "enum" ? "change" : "input", onChange);

  const range = rangeText(prop);
  const hint = [prop.description, range].filter(Boolean).join(" · ");
  const label = h("label", { for: id, class: "field-label" }, prop.title ?? name, h("code", { class: "field-name" }, name));
  const row = h(
    "div",
    { class: `field field-${kind}`, "data-field": name },
    kind === "boolean" ? h("div", { class: "field-check" }, input, label) : [label, input],
    extra,
    hint ? h("div", { class: "field-hint" }, hint) : null,
    h("div", { class: "field-error", hidden: true, "aria-live": "polite" }),
  );

  const get = (): unknown => {
    if (kind === "boolean") return (input as HTMLInputElement).checked;
    if (kind === "enum") {
      const found = prop.enum!.find((v) => String(v) === input.value);
      return found ?? input.value;
    }
    if (kind === "integer" || kind === "number") {
      const text = input.value.trim();
      if (text === "") return undefined;
      const n = Number(text);
      return Number.isFinite(n) ? n : text; // the server says what is wrong with it
    }
    return input.value;
  };
  const set = (value: unknown) => {
    if (kind === "boolean") (input as HTMLInputElement).checked = Boolean(value);
    else input.value = value === undefined || value === null ? "" : String(value);
  };
  return { name, prop, row, input, get, set };
}

/** Marks a row invalid with `message`, or clears it (null). */
export function setFieldError(row: Element, message: string | null): void {
  const slot = row.querySelector<HTMLElement>(".field-error");
  if (slot) {
    slot.textContent = message ?? "";
    slot.hidden = message === null;
  }
  row.classList.toggle("invalid", message !== null);
  for (const input of row.querySelectorAll("input, select")) {
    if (message === null) input.removeAttribute("aria-invalid");
    else input.setAttribute("aria-invalid", "true");
  }
}

/** Comma-separated grid values, typed like the field (unparseable ones go as text). */
export function parseValues(text: string, prop: SchemaProperty | undefined): unknown[] {
  const kind = prop ? kindOf(prop) : "string";
  return text
    .split(",")
    .map((s) => s.trim())
    .filter((s) => s !== "")
    .map((s) => {
      if (kind === "integer" || kind === "number") {
        const n = Number(s);
        return Number.isFinite(n) ? n : s;
      }
      if (kind === "boolean") return s === "true" ? true : s === "false" ? false : s;
      if (kind === "enum") return prop!.enum!.find((v) => String(v) === s) ?? s;
      return s;
    });
}
