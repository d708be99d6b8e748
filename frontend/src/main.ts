// The dashboard: projects, their recordings and jobs, sign-in, and the address of what is open
// (router.ts); the review and survey views live in review.ts (with landmarks.ts and reviewmap.ts)
// and survey.ts, the job table in jobs.ts, the one undo in undobutton.ts.
import "./style.css";
import { api, SignInNeeded, upload, type Me, type Project, type Recording } from "./api";
import { $, cell, showError } from "./dom";
import { follow, jobRow, loadJobs as loadProjectJobs, onJobEnd } from "./jobs";
import { closeReview, openReview, reviewFocus } from "./review";
import { go, showing, startRouting, type Route } from "./router";
import { closeSurvey, openSurvey, surveyRecording } from "./survey";
import { undoFor } from "./undobutton";

const EXPORTS = ["trajectory.tum", "map.pgm", "map.yaml", "graph.g2o", "cloud.ply", "cloud.las", "cloud.e57"];

let current: Project | null = null;

const loadJobs = async () => { if (current) await loadProjectJobs(current.id); };
onJobEnd(() => { loadRecordings().catch(showError); });

async function loadProjects() {
  const list = $<HTMLUListElement>("#projects");
  list.replaceChildren();
  for (const p of await api.projects()) {
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.href = `#/projects/${p.id}`;
    a.textContent = p.name;
    a.dataset.projectId = String(p.id);
    if (current?.id === p.id) li.className = "selected";
    a.onclick = (ev) => { ev.preventDefault(); go({ project: p.id }).catch(showError); };
    li.append(a);
    list.append(li);
  }
}

async function openProject(p: Project) {
  current = p;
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
    cell(row, r.summary.duration_s ? `${Math.round(Number(r.summary.duration_s))} s` : "");
    const show = document.createElement("button");
    show.textContent = "Show";
    show.className = "show-map";
    show.onclick = () => showMap(r);
    const open = (view: "review" | "survey") => go({ project: r.project_id, recording: r.id, view }).catch(showError);
    cell(row, show);
    const review = document.createElement("button");
    review.textContent = "Review";
    review.className = "review-loops";
    review.onclick = () => open("review");
    cell(row, review);
    const survey = document.createElement("button");
    survey.textContent = "Survey";
    survey.className = "open-survey";
    survey.onclick = () => open("survey");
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

/** Show what an address names: the project, and the recording's review or survey (one at a time). */
async function applyRoute(r: Route) {
  const projects = await api.projects();
  // no project named: the only one, if there is one
  const p = projects.find((x) => x.id === r.project) ?? (r.project === undefined && projects.length === 1 ? projects[0] : undefined);
  if (r.project !== undefined && !p) showError(`project ${r.project} does not exist (or is not yours to see)`);
  if (!p) {
    current = null;
    $("#project-panel").hidden = true;
    closeReview();
    closeSurvey();
    undoFor(null);
    await loadProjects();
    return;
  }
  if (r.project === undefined) showing({ project: p.id });
  if (current?.id !== p.id) await openProject(p);
  else await loadProjects();
  const rec = r.recording === undefined ? undefined : (await api.recordings(p.id)).find((x) => x.id === r.recording);
  if (r.recording !== undefined && !rec) showError(`recording ${r.recording} is not in project ${p.name}`);
  if (!rec || !r.view) {
    closeReview();
    closeSurvey();
    undoFor(null);
    return;
  }
  undoFor(rec.id);
  if (r.view === "review") {
    closeSurvey();
    await openReview(rec, r.candidate);
  } else {
    closeReview();
    await openSurvey(rec);
  }
}

/** Open the 3D viewer on what is selected here: the candidate under review, else the recording. */
async function viewerFocus() {
  const review = reviewFocus();
  const r = review?.recording ?? surveyRecording();
  if (!r) return;
  await api.viewerFocus({ recording_id: r.id, candidate_id: review?.candidate?.id ?? null });
}

$<HTMLFormElement>("#new-project").onsubmit = async (ev) => {
  ev.preventDefault();
  const form = ev.target as HTMLFormElement;
  const name = (form.elements.namedItem("name") as HTMLInputElement).value.trim();
  try {
    const p = await api.createProject(name);
    form.reset();
    await go({ project: p.id });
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
    await startRouting(applyRoute);
  } catch (e) { showError(e); }
})();
