import "./style.css";
import { api, SignInNeeded, upload, type Me, type GraphChange, type Job, type Landmark, type LoopCandidate, type MapGeometry, type Project, type Recording, type WeakStretch,
  type SubmapInfo, type Target } from "./api";
import { ReviewMap, type MapNode } from "./reviewmap";

const $ = <T extends HTMLElement>(sel: string) => document.querySelector(sel) as T;
const TERMINAL = new Set(["done", "failed", "cancelled"]);
const EXPORTS = ["trajectory.tum", "map.pgm", "map.yaml", "graph.g2o", "cloud.ply", "cloud.las", "cloud.e57"];

let current: Project | null = null;
const streams = new Map<number, EventSource>();

function showError(e: unknown) {
  const el = $<HTMLParagraphElement>("#error");
  el.textContent = e instanceof Error ? e.message : String(e);
  el.hidden = false;
  setTimeout(() => (el.hidden = true), 8000);
}

function cell(row: HTMLTableRowElement, text: string | Node) {
  const td = row.insertCell();
  if (typeof text === "string") td.textContent = text;
  else td.append(text);
  return td;
}

async function loadProjects() {
  const list = $<HTMLUListElement>("#projects");
  list.replaceChildren();
  for (const p of await api.projects()) {
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.href = `#project-${p.id}`;
    a.textContent = p.name;
    a.dataset.projectId = String(p.id);
    if (current?.id === p.id) li.className = "selected";
    a.onclick = (ev) => { ev.preventDefault(); openProject(p); };
    li.append(a);
    list.append(li);
  }
}

async function openProject(p: Project) {
  current = p;
  location.hash = `project-${p.id}`;
  $("#project-panel").hidden = false;
  $("#project-title").textContent = p.name;
  await Promise.all([loadProjects(), loadRecordings(), loadJobs()]);
}

function renderRecordings(recs: Recording[]) {
  const body = $<HTMLTableElement>("#recordings").tBodies[0];
  body.replaceChildren();
  for (const r of recs) {
    const row = body.insertRow();
    row.dataset.recordingId = String(r.id);
    cell(row, String(r.id));
    cell(row, r.name);
    cell(row, r.source_format);
    cell(row, String(r.summary.horizontal_scans ?? ""));
    cell(row, String(r.summary.horizontal_beams ?? ""));
    cell(row, r.summary.duration_s ? `${Math.round(r.summary.duration_s)} s` : "");
    const show = document.createElement("button");
    show.textContent = "Show";
    show.className = "show-map";
    show.onclick = () => showMap(r);
    cell(row, show);
    const review = document.createElement("button");
    review.textContent = "Review";
    review.className = "review-loops";
    review.onclick = () => openReview(r).catch(showError);
    cell(row, review);
    const survey = document.createElement("button");
    survey.textContent = "Survey";
    survey.className = "open-survey";
    survey.onclick = () => openSurvey(r).catch(showError);
    cell(row, survey);
    const links = document.createElement("span");
    for (const name of EXPORTS) {
      const a = document.createElement("a");
      a.href = `/api/recordings/${r.id}/exports/${name}`;
      a.textContent = name;
      links.append(a, " ");
    }
    cell(row, links);
  }
}

function showMap(r: Recording) {
  const fig = $<HTMLElement>("#map-preview");
  const img = fig.querySelector("img") as HTMLImageElement;
  img.onerror = () => { fig.hidden = true; showError(`recording ${r.id} has no map yet`); };
  img.src = `/api/recordings/${r.id}/map.png?t=${Date.now()}`;
  (fig.querySelector("figcaption") as HTMLElement).textContent = `${r.name}: 2D map (black: walls)`;
  fig.hidden = false;
}

async function loadRecordings() {
  if (current) renderRecordings(await api.recordings(current.id));
}

function jobRow(job: Job): HTMLTableRowElement {
  const body = $<HTMLTableElement>("#jobs").tBodies[0];
  let row = body.querySelector<HTMLTableRowElement>(`tr[data-job-id="${job.id}"]`);
  if (!row) {
    row = document.createElement("tr");
    row.dataset.jobId = String(job.id);
    const rows = [...body.rows];
    const after = rows.find((r) => Number(r.dataset.jobId) < job.id);
    body.insertBefore(row, after ?? null);
  }
  row.replaceChildren();
  row.dataset.status = job.status;
  cell(row, String(job.id));
  cell(row, job.status).className = `status ${job.status}`;
  cell(row, job.stage ? `${job.stage} (${job.finished_stages.length + (TERMINAL.has(job.status) ? 0 : 1)}/${job.stages.length})` : "");
  const bar = document.createElement("progress");
  bar.max = 1;
  bar.value = job.status === "done" ? 1 : job.fraction;
  cell(row, bar);
  cell(row, job.error || job.message);
  const actions = document.createElement("span");
  if (!TERMINAL.has(job.status)) {
    const b = document.createElement("button");
    b.textContent = "Cancel";
    b.onclick = () => api.cancel(job.id).then(jobRow).catch(showError);
    actions.append(b);
  }
  cell(row, actions);
  return row;
}

// -- loop review ----------------------------------------------------------------------------------
let reviewing: Recording | null = null;
let loops: LoopCandidate[] = [];
let selected = -1;
let reviewMap: ReviewMap | null = null;  // made when the review first opens (Leaflet needs a laid-out element)
let reviewNodes: MapNode[] = [];
let reviewStretches: WeakStretch[] = [];

/** The review map of the recording under review: its map, trajectory, loops and weak stretches. */
async function drawReviewMap() {
  if (!reviewing) return;
  const r = reviewing;
  reviewMap ??= new ReviewMap($("#review-map"), (id) => {
    const k = loops.findIndex((c) => c.id === id);
    if (k >= 0) {
      select(k);
      $<HTMLTableElement>("#loops").tBodies[0].rows[k]?.scrollIntoView({ block: "nearest" });
    } else showError(`candidate ${id} is not in the list as filtered: show all`);
  });
  try {
    const [geometry, graph] = await Promise.all([api.mapGeometry(r.id), api.graph(r.id)]);
    if (reviewing !== r) return;
    reviewNodes = graph.nodes;
    reviewMap.show(r.id, geometry, reviewNodes, loops, reviewStretches);
    $("#review-map").dataset.recording = String(r.id);
  } catch (e) { showError(e); }
}

const fmt = (v: number | null | undefined, digits = 2) => (v === null || v === undefined ? "" : v.toFixed(digits));

async function openReview(r: Recording) {
  reviewing = r;
  $("#review-panel").hidden = false;
  $("#review-title").textContent = `Loop review: ${r.name}`;
  undoSteps.length = 0;  // the steps belong to the recording they were made on
  showUndo();
  await Promise.all([loadLoops(), showGraphVersion(), loadSubmaps(), loadLandmarks(), showChange(), loadStretches()]);
  await drawReviewMap();
}

// -- weak stretches: where the map is unsure ----------------------------------------------------------
async function loadStretches() {
  if (!reviewing) return;
  const rows = await api.weakStretches(reviewing.id);
  reviewStretches = rows;
  const body = $<HTMLTableElement>("#weak-stretches").tBodies[0];
  body.replaceChildren();
  for (const w of rows) {
    const row = body.insertRow();
    row.dataset.stretchId = String(w.id);
    row.dataset.status = w.status;
    cell(row, String(w.id));
    cell(row, `${w.first_scan}–${w.last_scan}`);
    cell(row, `${w.length_m.toFixed(1)} m`);
    cell(row, w.explanation.join("; "));
    cell(row, w.advice);
    cell(row, w.status).className = `status ${w.status}`;
    cell(row, w.decided_by ? `${w.decided_by}${w.note ? `: ${w.note}` : ""}` : "");
    const b = document.createElement("button");
    const next = w.status === "open" ? "checked" : "open";
    b.textContent = next === "checked" ? "Mark checked" : "Reopen";
    b.dataset.role = "reviewer";
    b.onclick = async () => {
      try { await api.decideStretch(w.id, next, w.status, $<HTMLInputElement>("#reason").value.trim()); }
      catch (e) { showError(e); }
      await loadStretches();
    };
    cell(row, b);
  }
  if (!rows.length) {
    const row = body.insertRow();
    const c = cell(row, "The scans fixed the whole trajectory: nothing to tie down.");
    c.colSpan = 8;
  }
}

// -- virtual landmarks: the same feature clicked in two sub-maps ------------------------------------
let submaps: SubmapInfo[] = [];
const clicks: Record<"a" | "b", { submap_index: number; x: number; y: number } | null> = { a: null, b: null };

async function loadSubmaps() {
  if (!reviewing) return;
  submaps = await api.submaps(reviewing.id);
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
  if (!reviewing) return;
  const index = Number($<HTMLSelectElement>(`#submap-${side}`).value);
  const img = $<HTMLImageElement>(`#submap-img-${side}`);
  img.src = `/api/recordings/${reviewing.id}/submaps/${index}.png?t=${Date.now()}`;  // re-rendered after each optimisation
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

// Undo for landmark edits: each step knows how to put back what it changed (the server keeps
// every version in its event log as well).
const undoSteps: { label: string; run: () => Promise<unknown> }[] = [];

function pushUndo(label: string, run: () => Promise<unknown>) {
  undoSteps.push({ label, run });
  showUndo();
}

function showUndo() {
  const b = $<HTMLButtonElement>("#undo-landmark");
  const last = undoSteps[undoSteps.length - 1];
  b.disabled = !last;
  b.textContent = last ? `Undo ${last.label}` : "Undo";
}

async function undoLandmark() {
  const step = undoSteps.pop();
  showUndo();
  if (!step) return;
  try {
    await step.run();
  } catch (e) { showError(e); }
  await loadLandmarks();
}
$<HTMLButtonElement>("#undo-landmark").onclick = () => undoLandmark().catch(showError);

function parseSurveyed(text: string): [number, number, number] {
  const v = text.split(/[\s,;]+/).filter((x) => x !== "").map(Number);
  if ((v.length !== 2 && v.length !== 3) || v.some((x) => !Number.isFinite(x)))
    throw new Error(`surveyed coordinates: expected "x, y" or "x, y, z" in metres, got "${text}"`);
  return [v[0], v[1], v[2] ?? 0];
}

const asObservations = (lm: Landmark) =>
  lm.observations.map((o) => ({ node_index: o.node_index, x_local: o.x_local, y_local: o.y_local }));

async function loadLandmarks() {
  if (!reviewing) return;
  const body = $<HTMLTableElement>("#landmarks").tBodies[0];
  body.replaceChildren();
  for (const lm of await api.landmarks(reviewing.id)) {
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
        pushUndo(`surveyed ${lm.name}`, () => api.updateLandmark(lm.id, was ? { surveyed: was } : { clear_surveyed: true }));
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
          pushUndo(`clear ${lm.name}`, () => api.updateLandmark(lm.id, { surveyed: was }));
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
        const before = asObservations(lm);
        try {
          await api.updateLandmark(lm.id, { observations: [clicks.a, clicks.b] });
          pushUndo(`move of ${lm.name}`, () => api.updateLandmark(lm.id, { observations: before }));
          showSubmap("a");
          showSubmap("b");
          await loadLandmarks();
        } catch (e) { showError(e); }
      };
      actions.append(move);
    }
    const b = document.createElement("button");
    b.textContent = lm.deleted ? "Undo delete" : "Delete";
    b.className = lm.deleted ? "restore" : "delete";
    b.dataset.role = "reviewer";
    b.onclick = async () => {
      try {
        if (lm.deleted) await api.restoreLandmark(lm.id);
        else {
          await api.deleteLandmark(lm.id);
          pushUndo(`delete of ${lm.name}`, () => api.restoreLandmark(lm.id));
        }
        await loadLandmarks();
      } catch (e) { showError(e); }
    };
    actions.append(b);
    cell(row, actions);
  }
}

$<HTMLButtonElement>("#save-landmark").onclick = async () => {
  if (!reviewing || !clicks.a || !clicks.b) return;
  try {
    const lm = await api.addLandmark(reviewing.id, $<HTMLInputElement>("#landmark-name").value.trim(), [clicks.a, clicks.b]);
    pushUndo(`new ${lm.name}`, () => api.deleteLandmark(lm.id));
    showSubmap("a");
    showSubmap("b");
    await loadLandmarks();
  } catch (e) { showError(e); }
};

async function viewerFocus() {
  const r = reviewing ?? surveying;
  if (!r) return;
  const cand = reviewing && selected >= 0 ? loops[selected] : undefined;
  await api.viewerFocus({ recording_id: r.id, candidate_id: cand?.id ?? null });
}

/** After a re-optimisation: how far the trajectory moved, and the map with both. */
async function showChange() {
  if (!reviewing) return;
  const fig = $("#graph-change");
  let c: GraphChange;
  try {
    c = await api.graphChange(reviewing.id);
  } catch {
    fig.hidden = true;  // one version only: nothing to compare yet
    return;
  }
  fig.hidden = false;
  fig.dataset.after = String(c.after_version);
  fig.querySelector("img")!.src = `/api/recordings/${reviewing.id}/graph/change.png?t=${Date.now()}`;
  fig.querySelector("figcaption")!.textContent =
    `Graph version ${c.before_version} -> ${c.after_version}: the trajectory moved ${(100 * c.mean_m).toFixed(1)} cm ` +
    `on average, ${(100 * c.p95_m).toFixed(1)} cm at the 95th percentile, at most ${(100 * c.max_m).toFixed(1)} cm` +
    (c.max_at ? ` at (${c.max_at[0].toFixed(2)}, ${c.max_at[1].toFixed(2)})` : "") +
    `; rotation at most ${c.max_rotation_deg.toFixed(2)} degrees. Orange: before, blue: after, red ticks: the moves magnified.`;
}

async function showGraphVersion() {
  if (!reviewing) return;
  const g = await api.graph(reviewing.id);
  const n = g.edges.filter((e) => e.kind === "loop").length;
  $("#graph-version").textContent = `graph version ${g.version}, ${n} loop edges`;
  $("#graph-version").dataset.version = String(g.version);
}

/** The ids of the ticked candidates: a reload of the table (a decision, a finished job) keeps them. */
function tickedLoops(): Set<number> {
  return new Set([...$<HTMLTableElement>("#loops").tBodies[0].rows]
    .filter((r) => (r.querySelector("input.pick") as HTMLInputElement | null)?.checked)
    .map((r) => Number(r.dataset.candidateId)));
}

let loopsLoad = 0;  // only the latest of overlapping loads draws the table

async function loadLoops(untick: Iterable<number> = []) {
  if (!reviewing) return;
  const mine = ++loopsLoad;
  const fresh = await api.loops(reviewing.id, $<HTMLSelectElement>("#loop-filter").value || undefined);
  if (mine !== loopsLoad) return;
  loops = fresh;
  reviewMap?.setLoops(reviewNodes, loops);
  const ticked = tickedLoops();
  for (const id of untick) ticked.delete(id);
  const body = $<HTMLTableElement>("#loops").tBodies[0];
  body.replaceChildren();
  loops.forEach((c, k) => {
    const row = body.insertRow();
    row.dataset.candidateId = String(c.id);
    row.dataset.status = c.status;
    row.onclick = () => select(k);
    const tick = document.createElement("input");
    tick.type = "checkbox";
    tick.className = "pick";
    tick.checked = ticked.has(c.id);
    tick.onclick = (ev) => ev.stopPropagation();
    cell(row, tick);
    cell(row, String(c.id));
    const views = document.createElement("span");
    views.className = "thumbs";
    for (const side of ["a", "b"]) {
      const im = document.createElement("img");
      im.loading = "lazy";
      im.alt = `node ${side}`;
      im.src = `/api/loops/${c.id}/image/${side}?width=96`;
      views.append(im);
    }
    cell(row, views);
    cell(row, c.method);
    cell(row, `${c.node_a} → ${c.node_b}`);
    cell(row, fmt(c.image_score));
    cell(row, fmt(c.evidence.matched_fraction));
    cell(row, fmt(c.icp_fitness));
    cell(row, fmt(c.icp_rmse, 3));
    cell(row, c.evidence.correction_m === undefined ? "" : `${fmt(c.evidence.correction_m, 3)} m`);
    const st = cell(row, c.status);
    st.className = `status ${c.status}`;
    if (c.evidence.held_for_review) st.title = `held for review: ${c.evidence.held_for_review}`;
    cell(row, c.decided_by ? `${c.decided_by}${c.reason ? `: ${c.reason}` : ""}` : "");
    const actions = document.createElement("span");
    for (const [label, decision] of [["Approve", "approve"], ["Reject", "reject"]] as const) {
      const b = document.createElement("button");
      b.textContent = label;
      b.className = decision;
      b.dataset.role = "reviewer";
      b.onclick = (ev) => { ev.stopPropagation(); decide(k, decision); };
      actions.append(b);
    }
    cell(row, actions);
  });
  if (loops.length) select(Math.min(Math.max(selected, 0), loops.length - 1));
}

function select(k: number) {
  if (k < 0 || k >= loops.length) return;
  selected = k;
  const body = $<HTMLTableElement>("#loops").tBodies[0];
  [...body.rows].forEach((r, i) => r.classList.toggle("selected", i === k));
  const c = loops[k];
  reviewMap?.select(c.id);
  const fig = $<HTMLElement>("#loop-images");
  (fig.querySelector(".side-a") as HTMLImageElement).src = `/api/loops/${c.id}/image/a`;
  (fig.querySelector(".side-b") as HTMLImageElement).src = `/api/loops/${c.id}/image/b`;
  (fig.querySelector(".overlay") as HTMLImageElement).src = `/api/loops/${c.id}/overlay.png`;
  (fig.querySelector("figcaption") as HTMLElement).textContent =
    `candidate ${c.id}: node ${c.node_a} (left) and node ${c.node_b} (right), ${fmt(c.time_gap, 0)} s apart; ` +
    "below, their scans (red: node a, blue: node b) at the graph's estimate and at the match";
  const held = $<HTMLElement>("#loop-held");
  held.textContent = c.evidence.held_for_review ? `Held for review: ${c.evidence.held_for_review}` : "";
  held.hidden = !c.evidence.held_for_review;
  fig.hidden = false;
}

async function decide(k: number, decision: "approve" | "reject") {
  const c = loops[k];
  const reason = $<HTMLInputElement>("#reason").value.trim();
  try {
    await api.decide(c.id, decision, c.status, reason);
    selected = Math.min(k + 1, loops.length - 1);
  } catch (e) { showError(e); }
  await loadLoops([c.id]);
}

async function decideSelected(decision: "approve" | "reject") {
  const picked = [...$<HTMLTableElement>("#loops").tBodies[0].rows]
    .map((r, k) => [r, k] as const).filter(([r]) => (r.querySelector("input.pick") as HTMLInputElement).checked);
  if (!picked.length) return showError("tick the candidates to decide first (x selects the current one)");
  const reason = $<HTMLInputElement>("#reason").value.trim();
  const failed: string[] = [];
  const decided: number[] = [];
  for (const [, k] of picked) {  // one by one: each is its own conditional update
    try {
      await api.decide(loops[k].id, decision, loops[k].status, reason);
      decided.push(loops[k].id);
    } catch (e) { failed.push(`${loops[k].id}: ${e instanceof Error ? e.message : e}`); }
  }
  if (failed.length) showError(`not decided (still ticked): ${failed.join("; ")}`);
  $<HTMLInputElement>("#select-all-loops").checked = false;
  await loadLoops(decided);
}
$<HTMLButtonElement>("#approve-selected").onclick = () => decideSelected("approve");
$<HTMLButtonElement>("#reject-selected").onclick = () => decideSelected("reject");
$<HTMLInputElement>("#select-all-loops").onchange = (ev) => {
  const on = (ev.target as HTMLInputElement).checked;
  $<HTMLTableElement>("#loops").tBodies[0].querySelectorAll<HTMLInputElement>("input.pick").forEach((b) => (b.checked = on));
};
$<HTMLSelectElement>("#loop-filter").onchange = () => loadLoops().catch(showError);
$<HTMLButtonElement>("#reoptimise").onclick = async () => {
  if (!reviewing) return;
  try {
    const job = await api.optimise(reviewing.id);
    jobRow(job);
    follow(job);
  } catch (e) { showError(e); }
};
/** Where a key types text, it is not a shortcut (a ticked checkbox keeps the focus, and j/k/x still work). */
function typesText(el: EventTarget | null): boolean {
  if (!(el instanceof HTMLElement)) return false;
  if (el instanceof HTMLInputElement) return !["checkbox", "radio", "button", "submit", "reset"].includes(el.type);
  return el instanceof HTMLTextAreaElement || el instanceof HTMLSelectElement || el.isContentEditable;
}

document.addEventListener("keydown", (ev) => {
  if ($("#review-panel").hidden || typesText(ev.target)) return;
  if (ev.key === "z" && (ev.ctrlKey || ev.metaKey)) { ev.preventDefault(); undoLandmark().catch(showError); return; }
  if (ev.key === "j") select(selected + 1);
  else if (ev.key === "k") select(selected - 1);
  else if (ev.key === "a" && selected >= 0) decide(selected, "approve");
  else if (ev.key === "r" && selected >= 0) decide(selected, "reject");
  else if (ev.key === "x" && selected >= 0) {
    const b = $<HTMLTableElement>("#loops").tBodies[0].rows[selected]?.querySelector("input.pick") as HTMLInputElement | null;
    if (b) b.checked = !b.checked;
  }
});

// -- survey: targets, spans, measuring on the map ---------------------------------------------------
let surveying: Recording | null = null;
let geometry: MapGeometry | null = null;
let targets: Target[] = [];
let stretches: WeakStretch[] = [];  // drawn on the survey map
let measured: { x: number; y: number }[] = [];

async function openSurvey(r: Recording) {
  surveying = r;
  $("#survey-panel").hidden = false;
  $("#survey-title").textContent = `Survey: ${r.name}`;
  geometry = await api.mapGeometry(r.id);
  const img = $<HTMLImageElement>("#survey-map-img");
  img.src = `/api/recordings/${r.id}/map.png?t=${Date.now()}`;
  img.onload = () => drawPins();
  for (const [id, file] of [["export-csv", "report.csv"], ["report-html", "report.html"], ["report-pdf", "report.pdf"], ["report-json", "report"]]) {
    const a = $<HTMLAnchorElement>(`#${id}`);
    a.href = `/api/recordings/${r.id}/${file}`;
    if (id === "export-csv") a.download = `${r.name}-spans.csv`;
    if (id === "report-pdf") a.download = `${r.name}-report.pdf`;
  }
  measured = [];
  await loadSurvey();
}

function mapToPixel(x: number, y: number): [number, number] {
  const g = geometry!;
  const img = $<HTMLImageElement>("#survey-map-img");
  const sx = img.clientWidth / g.width, sy = img.clientHeight / g.height;
  return [((x - g.origin[0]) / g.resolution) * sx, (g.height - (y - g.origin[1]) / g.resolution) * sy];
}

function drawPins() {
  const layer = $<HTMLDivElement>("#survey-markers");
  layer.replaceChildren();
  if (!geometry) return;
  const pin = (x: number, y: number, cls: string, label: string) => {
    const [px, py] = mapToPixel(x, y);
    const p = document.createElement("span");
    p.className = `pin ${cls}`;
    p.style.left = `${px}px`;
    p.style.top = `${py}px`;
    const l = document.createElement("span");
    l.className = "label";
    l.style.left = `${px}px`;
    l.style.top = `${py}px`;
    l.textContent = label;
    layer.append(p, l);
  };
  // the weak stretches under the pins: orange paths, each named
  const svg = document.createElementNS("http://www.w3.org/2000/svg", "svg");
  svg.classList.add("stretches");
  for (const w of stretches) {
    if (w.path.length < 2) continue;
    const line = document.createElementNS("http://www.w3.org/2000/svg", "polyline");
    line.setAttribute("points", w.path.map(([x, y]) => mapToPixel(x, y).join(",")).join(" "));
    line.setAttribute("class", `stretch ${w.status}`);
    line.dataset.stretchId = String(w.id);
    const title = document.createElementNS("http://www.w3.org/2000/svg", "title");
    title.textContent = `weak stretch ${w.id} (${w.status}): ${w.explanation.join("; ")}`;
    line.append(title);
    svg.append(line);
  }
  layer.append(svg);
  for (const t of targets) if (t.located && t.x !== null && t.y !== null) pin(t.x, t.y, t.role, t.name);
  measured.forEach((m, k) => pin(m.x, m.y, "measure", k === 0 ? "A" : "B"));
}

$<HTMLImageElement>("#survey-map-img").onclick = async (ev) => {
  if (!surveying || !geometry) return;
  const img = ev.target as HTMLImageElement;
  const r = img.getBoundingClientRect();
  const col = ((ev.clientX - r.left) / r.width) * geometry.width;
  const row = ((ev.clientY - r.top) / r.height) * geometry.height;
  const x = geometry.origin[0] + col * geometry.resolution;
  const y = geometry.origin[1] + (geometry.height - row) * geometry.resolution;
  const mode = (document.querySelector("input[name=map-mode]:checked") as HTMLInputElement).value;
  if (mode === "place") {
    const id = Number($<HTMLSelectElement>("#place-target").value);
    if (!id) return showError("pick the target to place first");
    try { await api.moveTarget(id, x, y); await loadSurvey(); } catch (e) { showError(e); }
    return;
  }
  measured = measured.length >= 2 ? [{ x, y }] : [...measured, { x, y }];
  const out = $("#measure-readout");
  if (measured.length === 2) {
    const d = Math.hypot(measured[1].x - measured[0].x, measured[1].y - measured[0].y);
    out.textContent = `distance ${d.toFixed(3)} m (horizontal = 3D on the 2D map)`;
    out.dataset.distance = d.toFixed(4);
  } else {
    out.textContent = "click the second point";
  }
  $<HTMLButtonElement>("#save-span").disabled = measured.length !== 2;
  drawPins();
};

$<HTMLButtonElement>("#save-span").onclick = async () => {
  if (!surveying || measured.length !== 2) return;
  const rid = surveying.id;
  const base = $<HTMLInputElement>("#span-name").value.trim() || `span ${Date.now() % 100000}`;
  const ref = $<HTMLInputElement>("#span-ref").value;
  try {
    const [a, b] = await Promise.all(measured.map((m, k) =>
      api.addTarget(rid, { name: `${base} ${k === 0 ? "A" : "B"}`, role: "clicked", x: m.x, y: m.y, z: 0 })));
    await api.addSpan(rid, { a: a.name, b: b.name, name: base, ...(ref ? { reference: Number(ref) } : {}) });
    measured = [];
    $<HTMLButtonElement>("#save-span").disabled = true;
    $("#measure-readout").textContent = "";
    await loadSurvey();
  } catch (e) { showError(e); }
};

async function loadSurvey() {
  if (!surveying) return;
  const rid = surveying.id;
  const [ts, spans, weak] = await Promise.all([api.targets(rid), api.spans(rid), api.weakStretches(rid)]);
  targets = ts;
  stretches = weak;
  const tbody = $<HTMLTableElement>("#targets").tBodies[0];
  tbody.replaceChildren();
  for (const t of ts) {
    const row = tbody.insertRow();
    row.dataset.targetId = String(t.id);
    cell(row, String(t.id));
    cell(row, t.name);
    cell(row, t.role);
    cell(row, t.located ? fmt(t.x, 3) : "not placed");
    cell(row, fmt(t.y, 3));
    cell(row, fmt(t.z, 2));
    cell(row, t.surveyed ? t.surveyed.map((v) => v.toFixed(3)).join(", ") : "");
    const del = document.createElement("button");
    del.textContent = "Delete";
    del.dataset.role = "reviewer";
    del.onclick = () => confirm(`Delete target ${t.name} and its spans?`) &&
      api.deleteTarget(t.id).then(loadSurvey).catch(showError);
    cell(row, del);
  }
  for (const id of ["place-target", "span-a", "span-b"]) {
    const sel = $<HTMLSelectElement>(`#${id}`);
    const keep = sel.value;
    sel.replaceChildren(...ts.map((t) => new Option(t.name, id === "place-target" ? String(t.id) : t.name)));
    if ([...sel.options].some((o) => o.value === keep)) sel.value = keep;
  }
  const sbody = $<HTMLTableElement>("#spans").tBodies[0];
  sbody.replaceChildren();
  for (const sp of spans) {
    const row = sbody.insertRow();
    row.dataset.spanId = String(sp.id);
    if (sp.passed === false) row.className = "fail";
    cell(row, String(sp.id));
    cell(row, sp.name);
    cell(row, `${sp.target_a} – ${sp.target_b}`);
    cell(row, sp.reference_m === null ? "" : `${sp.reference_m.toFixed(4)} (${sp.reference_source})`);
    cell(row, fmt(sp.distance_3d_m, 4));
    cell(row, fmt(sp.horizontal_m, 4));
    cell(row, sp.error_m === null ? "" : `${(100 * sp.error_m).toFixed(1)} cm`);
    cell(row, sp.passed === null ? "" : sp.passed ? "pass" : "fail");
    cell(row, sp.verified_by_map === null ? "" : sp.verified_by_map ? "verified"
      : `not verified (weak ${sp.weak_stretches.join(", ")})`).className = sp.verified_by_map === false ? "unverified" : "";
    const del = document.createElement("button");
    del.textContent = "Delete";
    del.dataset.role = "reviewer";
    del.onclick = () => api.deleteSpan(sp.id).then(loadSurvey).catch(showError);
    cell(row, del);
  }
  const judged = spans.filter((x) => x.passed !== null);
  $("#span-summary").textContent = judged.length
    ? `${judged.filter((x) => x.passed).length} of ${judged.length} spans within tolerance (graph version ${spans[0].graph_version})`
    : `${spans.length} spans, none with a reference yet`;
  drawPins();
}

async function readFile(id: string): Promise<[string, string]> {
  const f = $<HTMLInputElement>(`#${id}`).files?.[0];
  if (!f) throw new Error("choose a CSV file first");
  return [await f.text(), f.name];
}

$<HTMLButtonElement>("#import-targets").onclick = async () => {
  if (!surveying) return;
  try {
    const [text, name] = await readFile("targets-file");
    await api.importTargets(surveying.id, text, $<HTMLSelectElement>("#targets-role").value, name);
    await loadSurvey();
  } catch (e) { showError(e); }
};
$<HTMLButtonElement>("#import-refs").onclick = async () => {
  if (!surveying) return;
  try {
    const [text, name] = await readFile("refs-file");
    await api.importSpans(surveying.id, text, name);
    await loadSurvey();
  } catch (e) { showError(e); }
};
$<HTMLButtonElement>("#add-span").onclick = async () => {
  if (!surveying) return;
  const a = $<HTMLSelectElement>("#span-a").value, b = $<HTMLSelectElement>("#span-b").value;
  const ref = $<HTMLInputElement>("#span-ref").value;
  try {
    await api.addSpan(surveying.id, { a, b, ...(ref ? { reference: Number(ref) } : {}) });
    await loadSurvey();
  } catch (e) { showError(e); }
};
window.addEventListener("resize", () => drawPins());

function follow(job: Job) {
  if (TERMINAL.has(job.status) || streams.has(job.id)) return;
  const es = new EventSource(`/api/jobs/${job.id}/events`);
  streams.set(job.id, es);
  es.addEventListener("progress", (ev) => jobRow(JSON.parse((ev as MessageEvent).data)));
  es.addEventListener("end", () => {
    es.close();
    streams.delete(job.id);
    api.jobs(job.project_id).then((js) => js.filter((j) => j.id === job.id).forEach(jobRow)).catch(showError);
    loadRecordings().catch(showError);
    if (reviewing && job.recording_id === reviewing.id) {
      showGraphVersion().catch(showError);
      loadLoops().catch(showError);
      loadLandmarks().catch(showError);
      loadSubmaps().catch(showError);
      showChange().catch(showError);
      drawReviewMap().catch(showError);
    }
    if (surveying && job.recording_id === surveying.id) loadSurvey().catch(showError);
  });
  es.onerror = () => { es.close(); streams.delete(job.id); setTimeout(() => loadJobs(), 2000); };
}

async function loadJobs() {
  if (!current) return;
  $<HTMLTableElement>("#jobs").tBodies[0].replaceChildren();
  for (const j of await api.jobs(current.id)) {
    jobRow(j);
    follow(j);
  }
}

$<HTMLFormElement>("#new-project").onsubmit = async (ev) => {
  ev.preventDefault();
  const form = ev.target as HTMLFormElement;
  const name = (form.elements.namedItem("name") as HTMLInputElement).value.trim();
  try {
    const p = await api.createProject(name);
    form.reset();
    await openProject(p);
  } catch (e) { showError(e); }
};

$<HTMLFormElement>("#upload").onsubmit = async (ev) => {
  ev.preventDefault();
  if (!current) return;
  const input = (ev.target as HTMLFormElement).elements.namedItem("file") as HTMLInputElement;
  const file = input.files?.[0];
  if (!file) return;
  const bar = $<HTMLProgressElement>("#upload-progress");
  bar.hidden = false;
  try {
    const job = await upload(current.id, file, (f) => (bar.value = f));
    jobRow(job);
    follow(job);
  } catch (e) { showError(e); } finally { bar.hidden = true; bar.value = 0; }
};

$<HTMLFormElement>("#import-path").onsubmit = async (ev) => {
  ev.preventDefault();
  if (!current) return;
  const input = (ev.target as HTMLFormElement).elements.namedItem("path") as HTMLInputElement;
  try {
    const job = await api.importPath(current.id, input.value.trim());
    jobRow(job);
    follow(job);
  } catch (e) { showError(e); }
};

const userInput = $<HTMLInputElement>("#user");
userInput.value = localStorage.getItem("slamdesk-user") || "";
userInput.onchange = () => localStorage.setItem("slamdesk-user", userInput.value.trim());

/** Show what the role may use: controls marked data-role="reviewer" / "admin" (also those drawn
 * later, in tables) are absent below it; the style sheet keys on the body's role. */
function applyRole(me: Me) {
  document.body.dataset.role = me.role;
  $("#local-user").hidden = me.mode !== "local";
  $("#signed-in").hidden = me.mode === "local";
  $("#who").textContent = `${me.name} (${me.role})`;
}

$<HTMLFormElement>("#login").onsubmit = async (ev) => {
  ev.preventDefault();
  const form = ev.target as HTMLFormElement;
  const field = (n: string) => (form.elements.namedItem(n) as HTMLInputElement).value;
  try {
    await api.login(field("name").trim(), field("password"));
    location.reload();
  } catch (e) {
    $("#login-error").textContent = e instanceof Error ? e.message : String(e);
  }
};

$<HTMLButtonElement>("#logout").onclick = async () => {
  try { await api.logout(); } finally { location.reload(); }
};

(async () => {
  let me: Me;
  try {
    me = await api.me();
  } catch (e) {
    if (e instanceof SignInNeeded) { $("#login").hidden = false; return; }
    showError(e);
    return;
  }
  $("#app").hidden = false;
  applyRole(me);
  try {
    const v = await api.viewer();
    if (v.url) {
      const a = $<HTMLAnchorElement>("#viewer-link");
      a.href = v.url;
      a.hidden = false;
      // the viewer opens on what is selected here: the candidate under review, else the recording
      a.onclick = () => { viewerFocus().catch(showError); };
      const b = $<HTMLButtonElement>("#view-in-3d");
      b.hidden = false;
      b.onclick = async () => {
        try {
          await viewerFocus();
          window.open(v.url!, "slamdesk-viewer");
        } catch (e) { showError(e); }
      };
    }
    const projects = await api.projects();
    const m = /^#project-(\d+)$/.exec(location.hash);
    const p = projects.find((x) => m && x.id === Number(m[1])) ?? (projects.length === 1 ? projects[0] : undefined);
    await loadProjects();
    if (p) await openProject(p);
  } catch (e) { showError(e); }
})();
