// One undo for every edit on the recording open here (a loop decision, a weak stretch checked, a
// landmark, a target, a span), kept by the server: its event log is the stack (backend undo.py),
// so the 3D viewer's Undo and this one are the same, and a reload loses nothing. The button
// names what it will take back; the server refuses (409) if that is no longer the newest edit.
import { api, onEdit, type Undo } from "./api";
import { $, showError, typesText } from "./dom";

let recordingId: number | null = null;
let shown: Undo | null = null;
let reads = 0;  // only the newest of overlapping reads draws the button
const listeners: ((recordingId: number) => void)[] = [];

/** Call `listener` after an undo on a recording: the views showing it reload. */
export function onUndone(listener: (recordingId: number) => void) {
  listeners.push(listener);
}

/** The recording the Undo button is for (null: none open). */
export function undoFor(rid: number | null) {
  recordingId = rid;
  refresh().catch(showError);
}

async function refresh() {
  const b = $<HTMLButtonElement>("#undo");
  const rid = recordingId;
  b.hidden = rid === null;
  if (rid === null) return;
  const mine = ++reads;
  const next = await api.nextUndo(rid);
  if (mine !== reads || rid !== recordingId) return;
  shown = next;
  b.disabled = next.event_id === null;
  b.textContent = next.label ? `Undo ${next.label}` : "Undo";
  b.dataset.eventId = String(next.event_id ?? "");
}

export async function undo() {
  const rid = recordingId;
  if (rid === null || !shown?.event_id) return;
  try {
    await api.undo(rid, shown.event_id);
  } catch (e) { showError(e); }
  await refresh();
  for (const l of listeners) l(rid);
}

$<HTMLButtonElement>("#undo").onclick = () => undo().catch(showError);
onEdit(() => { refresh().catch(showError); });
// ctrl+z (cmd+z) anywhere a recording is open, except in a text field (there it undoes typing)
document.addEventListener("keydown", (ev) => {
  if (ev.key !== "z" || !(ev.ctrlKey || ev.metaKey) || ev.shiftKey || recordingId === null || typesText(ev.target)) return;
  ev.preventDefault();
  undo().catch(showError);
});
