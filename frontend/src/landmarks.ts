// Virtual landmarks in the review panel: two sub-maps side by side, the same feature clicked in
// each, saved; surveyed coordinates make a control point; move, delete (undobutton.ts takes each back).
import { api, type Recording, type SubmapInfo } from "./api";
import { $, cell, fmt, showError } from "./dom";

let recording: Recording | null = null;

export async function openLandmarks(r: Recording) {
  recording = r;
  await Promise.all([loadSubmaps(), loadLandmarks()]);
}

// -- virtual landmarks: the same feature clicked in two sub-maps ------------------------------------
let submaps: SubmapInfo[] = [];
const clicks: Record<"a" | "b", { submap_index: number; x: number; y: number } | null> = { a: null, b: null };

export async function loadSubmaps() {
  if (!recording) return;
  submaps = await api.submaps(recording.id);
  (["a", "b"] as const).forEach((side, k) => {
    const sel = $<HTMLSelectElement>(`#submap-${side}`);
    const was = sel.value;  // a reload (after a re-optimisation) keeps the reviewer's choice
    sel.replaceChildren(...submaps.map((sm) => new Option(`${sm.index}`, String(sm.index))));
    sel.value = submaps.some((sm) => String(sm.index) === was) ? was
      : String(k === 0 ? submaps[0]?.index ?? 0 : submaps[submaps.length - 1]?.index ?? 0);
    sel.onchange = () => showSubmap(side);
    showSubmap(side);
  });
}

function showSubmap(side: "a" | "b") {
  if (!recording) return;
  const index = Number($<HTMLSelectElement>(`#submap-${side}`).value);
  const img = $<HTMLImageElement>(`#submap-img-${side}`);
  img.src = `/api/recordings/${recording.id}/submaps/${index}.png?t=${Date.now()}`;  // re-rendered after each optimisation
  img.dataset.submap = String(index);
  clicks[side] = null;
  (img.parentElement!.querySelector(".marker") as HTMLElement).hidden = true;
  $<HTMLButtonElement>("#save-landmark").disabled = true;
  img.onclick = (ev) => {
    const sm = submaps.find((x) => x.index === index);
    if (!sm) return;
    const r = img.getBoundingClientRect();
    const col = ((ev.clientX - r.left) / r.width) * sm.width;
    const row = ((ev.clientY - r.top) / r.height) * sm.height;
    clicks[side] = { submap_index: index, x: sm.origin[0] + col * sm.resolution,
                     y: sm.origin[1] + (sm.height - row) * sm.resolution };
    const mk = img.parentElement!.querySelector(".marker") as HTMLElement;
    mk.style.left = `${ev.clientX - r.left}px`;
    mk.style.top = `${ev.clientY - r.top}px`;
    mk.hidden = false;
    $<HTMLButtonElement>("#save-landmark").disabled = !(clicks.a && clicks.b);
  };
}

function parseSurveyed(text: string): [number, number, number] {
  const v = text.split(/[\s,;]+/).filter((x) => x !== "").map(Number);
  if ((v.length !== 2 && v.length !== 3) || v.some((x) => !Number.isFinite(x)))
    throw new Error(`surveyed coordinates: expected "x, y" or "x, y, z" in metres, got "${text}"`);
  return [v[0], v[1], v[2] ?? 0];
}

export async function loadLandmarks() {
  if (!recording) return;
  const body = $<HTMLTableElement>("#landmarks").tBodies[0];
  body.replaceChildren();
  for (const lm of await api.landmarks(recording.id)) {
    const row = body.insertRow();
    row.dataset.landmarkId = String(lm.id);
    row.dataset.deleted = String(lm.deleted);
    row.dataset.kind = lm.kind;
    cell(row, String(lm.id));
    cell(row, lm.deleted ? `${lm.name} (deleted)` : lm.name);
    cell(row, lm.kind);
    cell(row, lm.observations.map((o) => o.submap_index).join(", "));
    cell(row, fmt(lm.x));
    cell(row, fmt(lm.y));
    const surveyed = document.createElement("span");
    const was: [number, number, number] | null = lm.surveyed_x === null || lm.surveyed_y === null ? null
      : [lm.surveyed_x, lm.surveyed_y, lm.surveyed_z ?? 0];
    const input = document.createElement("input");
    input.className = "surveyed";
    input.placeholder = "x, y, z";
    input.size = 18;
    input.value = was ? was.map((v) => v.toFixed(3)).join(", ") : "";
    input.disabled = lm.deleted;
    const set = document.createElement("button");
    set.textContent = "Set";
    set.className = "set-surveyed";
    set.dataset.role = "reviewer";
    set.disabled = lm.deleted;
    set.onclick = async () => {
      try {
        await api.updateLandmark(lm.id, { surveyed: parseSurveyed(input.value) });
        await loadLandmarks();
      } catch (e) { showError(e); }
    };
    surveyed.append(input, set);
    if (was && !lm.deleted) {
      const clear = document.createElement("button");
      clear.textContent = "Clear";
      clear.className = "clear-surveyed";
      clear.dataset.role = "reviewer";
      clear.onclick = async () => {
        try {
          await api.updateLandmark(lm.id, { clear_surveyed: true });
          await loadLandmarks();
        } catch (e) { showError(e); }
      };
      surveyed.append(clear);
    }
    cell(row, surveyed);
    const actions = document.createElement("span");
    if (!lm.deleted) {
      const move = document.createElement("button");
      move.textContent = "Move to clicks";
      move.className = "move";
      move.dataset.role = "reviewer";
      move.title = "replace its observations with the two points clicked above";
      move.onclick = async () => {
        if (!clicks.a || !clicks.b) { showError(new Error("click the feature in both sub-maps first")); return; }
        try {
          await api.updateLandmark(lm.id, { observations: [clicks.a, clicks.b] });
          showSubmap("a");
          showSubmap("b");
          await loadLandmarks();
        } catch (e) { showError(e); }
      };
      actions.append(move);
    }
    const b = document.createElement("button");
    b.textContent = lm.deleted ? "Restore" : "Delete";
    b.className = lm.deleted ? "restore" : "delete";
    b.dataset.role = "reviewer";
    b.onclick = async () => {
      try {
        if (lm.deleted) await api.restoreLandmark(lm.id);
        else await api.deleteLandmark(lm.id);
        await loadLandmarks();
      } catch (e) { showError(e); }
    };
    actions.append(b);
    cell(row, actions);
  }
}

$<HTMLButtonElement>("#save-landmark").onclick = async () => {
  if (!recording || !clicks.a || !clicks.b) return;
  try {
    await api.addLandmark(recording.id, $<HTMLInputElement>("#landmark-name").value.trim(), [clicks.a, clicks.b]);
    showSubmap("a");
    showSubmap("b");
    await loadLandmarks();
  } catch (e) { showError(e); }
};
