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

export const fmt = (v: number | null | undefined, digits = 2) => (v === null || v === undefined ? "" : v.toFixed(digits));
