// Small helpers every view uses: the element by selector, a table cell, the error line, numbers.

export const $ = <T extends HTMLElement>(sel: string) => document.querySelector(sel) as T;

export function showError(e: unknown) {
  const el = $<HTMLParagraphElement>("#error");
  el.textContent = e instanceof Error ? e.message : String(e);
  el.hidden = false;
  setTimeout(() => (el.hidden = true), 8000);
}

export function cell(row: HTMLTableRowElement, text: string | Node) {
  const td = row.insertCell();
  if (typeof text === "string") td.textContent = text;
  else td.append(text);
  return td;
}

/** A number with `digits` decimals; anything else (missing, or a free-form field that is not a number) blank. */
export const fmt = (v: unknown, digits = 2) => (typeof v === "number" ? v.toFixed(digits) : "");

/** Where a key types text, it is not a shortcut (a ticked checkbox keeps the focus, and shortcuts still work). */
export function typesText(el: EventTarget | null): boolean {
  if (!(el instanceof HTMLElement)) return false;
  if (el instanceof HTMLInputElement) return !["checkbox", "radio", "button", "submit", "reset"].includes(el.type);
  return el instanceof HTMLTextAreaElement || el instanceof HTMLSelectElement || el.isContentEditable;
}
