// The loop review: the candidates' table with their evidence, approve / reject (one, or the
// ticked ones), the review map, the weak stretches, the graph's version and what the last
// re-optimisation changed; keyboard shortcuts. The selected candidate is in the address.
import { api, type GraphChange, type LoopCandidate, type Recording, type WeakStretch } from "./api";
import { $, cell, fmt, showError, typesText } from "./dom";
import { follow, jobRow, onJobEnd } from "./jobs";
import { loadLandmarks, loadSubmaps, openLandmarks } from "./landmarks";
import { ReviewMap, type MapNode } from "./reviewmap";
import { showing } from "./router";
import { onUndone } from "./undobutton";

let reviewing: Recording | null = null;
let loops: LoopCandidate[] = [];
let selected = -1;
let selectedId: number | null = null;  // kept across reloads: a decision re-sorts the list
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
    const [geometry, graph, targets] = await Promise.all([api.mapGeometry(r.id), api.graph(r.id), api.targets(r.id)]);
    if (reviewing !== r) return;
    reviewNodes = graph.nodes;
    reviewMap.show(r.id, geometry, reviewNodes, loops, reviewStretches, targets);
    $("#review-map").dataset.recording = String(r.id);
  } catch (e) { showError(e); }
}


/** Open the review of a recording, with a candidate selected (its id; else the first). */
export async function openReview(r: Recording, candidateId?: number) {
  const again = reviewing?.id === r.id;
  reviewing = r;
  $("#review-panel").hidden = false;
  $("#review-title").textContent = `Loop review: ${r.name}`;
  if (!again) { selected = -1; selectedId = null; }
  wanted = candidateId ?? null;
  if (again && loops.length) {  // Back or Forward within the review: only the selection changes
    selectWanted();
    return;
  }
  await Promise.all([loadLoops(), showGraphVersion(), openLandmarks(r), showChange(), loadStretches()]);
  await drawReviewMap();
}

export function closeReview() {
  reviewing = null;
  loops = [];
  $("#review-panel").hidden = true;
}

let wanted: number | null = null;  // the candidate the address names, selected once the list is in

function selectWanted() {
  if (wanted === null) return;
  const k = loops.findIndex((c) => c.id === wanted);
  if (k < 0) showError(`candidate ${wanted} is not in the list as filtered: show all`);
  else select(k);
  wanted = null;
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
  const filter = $<HTMLSelectElement>("#loop-filter").value;  // the page's options are the API's statuses
  const fresh = await api.loops(reviewing.id, filter ? (filter as LoopCandidate["status"]) : undefined);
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
  const same = loops.findIndex((c) => c.id === selectedId);
  if (wanted !== null) selectWanted();
  else if (same >= 0) select(same);
  else if (loops.length) select(Math.min(Math.max(selected, 0), loops.length - 1));
}

function select(k: number) {
  if (k < 0 || k >= loops.length) return;
  selected = k;
  selectedId = loops[k].id;
  const body = $<HTMLTableElement>("#loops").tBodies[0];
  [...body.rows].forEach((r, i) => r.classList.toggle("selected", i === k));
  const c = loops[k];
  if (reviewing) showing({ project: reviewing.project_id, recording: reviewing.id, view: "review", candidate: c.id });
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
    selectedId = loops[selected].id;  // the next one comes up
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
document.addEventListener("keydown", (ev) => {
  if ($("#review-panel").hidden || typesText(ev.target) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (ev.key === "j") select(selected + 1);
  else if (ev.key === "k") select(selected - 1);
  else if (ev.key === "a" && selected >= 0) decide(selected, "approve");
  else if (ev.key === "r" && selected >= 0) decide(selected, "reject");
  else if (ev.key === "x" && selected >= 0) {
    const b = $<HTMLTableElement>("#loops").tBodies[0].rows[selected]?.querySelector("input.pick") as HTMLInputElement | null;
    if (b) b.checked = !b.checked;
  }
});

/** What the 3D viewer should open on: the recording under review and its selected candidate. */
export function reviewFocus(): { recording: Recording; candidate: LoopCandidate | undefined } | null {
  return reviewing ? { recording: reviewing, candidate: selected >= 0 ? loops[selected] : undefined } : null;
}

function reloadAll() {
  showGraphVersion().catch(showError);
  loadLoops().catch(showError);
  loadLandmarks().catch(showError);
  loadSubmaps().catch(showError);
  showChange().catch(showError);
  drawReviewMap().catch(showError);
  loadStretches().catch(showError);
}
onJobEnd((job) => { if (reviewing && job.recording_id === reviewing.id) reloadAll(); });
onUndone((rid) => { if (reviewing?.id === rid) reloadAll(); });
