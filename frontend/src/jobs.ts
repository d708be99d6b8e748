// The job table: a row per job with its progress, followed live (server-sent events) until it
// ends; the views that show a recording listen for the end of its jobs (onJobEnd).
import { api, type Job } from "./api";
import { $, cell, showError } from "./dom";

const TERMINAL = new Set(["done", "failed", "cancelled"]);
const streams = new Map<number, EventSource>();
const listeners: ((job: Job) => void)[] = [];

/** Call `listener` with every followed job that ends (done, failed or cancelled). */
export function onJobEnd(listener: (job: Job) => void) {
  listeners.push(listener);
}

export function jobRow(job: Job): HTMLTableRowElement {
  const body = $<HTMLTableElement>("#jobs").tBodies[0];
  let row = body.querySelector<HTMLTableRowElement>(`tr[data-job-id="${job.id}"]`);
  if (!row) {
    row = document.createElement("tr");
    row.dataset.jobId = String(job.id);
    const rows = [...body.rows];
    const after = rows.find((r) => Number(r.dataset.jobId) < job.id);
    body.insertBefore(row, after ?? null);
  }
  // the map so far: the same image kept while no newer one is drawn (it is not cached)
  const kept = row.querySelector<HTMLImageElement>("img.preview");
  row.replaceChildren();
  row.dataset.status = job.status;
  cell(row, String(job.id));
  cell(row, job.status).className = `status ${job.status}`;
  cell(row, job.stage ? `${job.stage} (${job.finished_stages.length + (TERMINAL.has(job.status) ? 0 : 1)}/${job.stages.length})` : "");
  const bar = document.createElement("progress");
  bar.max = 1;
  bar.value = job.status === "done" ? 1 : job.fraction;
  cell(row, bar);
  const message = cell(row, job.error || job.message);
  if (job.preview_at && !TERMINAL.has(job.status)) {
    let img = kept;
    if (!img || img.dataset.at !== job.preview_at) {
      img = document.createElement("img");
      img.className = "preview";
      img.alt = `job ${job.id}: the map so far`;
      img.dataset.at = job.preview_at;
      img.src = `/api/jobs/${job.id}/preview.png?at=${encodeURIComponent(job.preview_at)}`;
    }
    message.append(img);
  }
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

export function follow(job: Job) {
  if (TERMINAL.has(job.status) || streams.has(job.id)) return;
  const es = new EventSource(`/api/jobs/${job.id}/events`);
  streams.set(job.id, es);
  let stage: string | null | undefined;
  es.addEventListener("progress", (ev) => {
    const j: Job = JSON.parse((ev as MessageEvent).data);
    jobRow(j);
    if (j.stage !== stage) { stage = j.stage; loadWorkers().catch(showError); } // who runs it, at which stage
  });
  es.addEventListener("end", () => {
    es.close();
    streams.delete(job.id);
    api.jobs(job.project_id).then((js) => js.filter((j) => j.id === job.id).forEach(jobRow)).catch(showError);
    loadWorkers().catch(showError);
    for (const l of listeners) l(job);
  });
  es.onerror = () => { es.close(); streams.delete(job.id); setTimeout(() => loadJobs(job.project_id), 2000); };
}

/** The project's jobs, the running ones followed; the workers that run them under the table. */
export async function loadJobs(projectId: number) {
  $<HTMLTableElement>("#jobs").tBodies[0].replaceChildren();
  for (const j of await api.jobs(projectId)) {
    jobRow(j);
    follow(j);
  }
  await loadWorkers();
}

/** One line: each worker, what it runs, and the ones not heard from (their jobs go to another). */
export async function loadWorkers() {
  const ws = await api.workers();
  const p = $<HTMLParagraphElement>("#workers");
  p.textContent = ws.length === 0 ? "Workers: none running (jobs wait in the queue)" : "Workers: " + ws.map((w) =>
    !w.alive ? `${w.name} (${w.kind}, not heard from since ${new Date(w.seen_at).toLocaleTimeString()})`
      : w.job_id ? `${w.name} (${w.kind}, job ${w.job_id}: ${w.stage ?? ""} ${Math.round(100 * (w.fraction ?? 0))}%)`
        : `${w.name} (${w.kind}, idle)`).join(" · ");
}
