// The slamdesk API, typed by the server's own OpenAPI document: api-schema.d.ts is generated
// from it (scripts/openapi_types.py, checked by tests/test_api_types.py), so a route or a
// field that changes on the server fails the dashboard's type check, not a user's click.

import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./api-schema";

type S = components["schemas"];
export type ObservationIn = S["ObservationIn"];
export type LandmarkUpdate = S["LandmarkUpdate"];

export function user(): string {
  return localStorage.getItem("slamdesk-user") || "";
}

/** Thrown for a 401: the page shows the sign-in form. */
export class SignInNeeded extends Error {}

function headers(extra: Record<string, string> = {}): Record<string, string> {
  // the server refuses a change without this header: a page on another site cannot send it
  const h: Record<string, string> = { "X-Requested-With": "slamdesk", ...extra };
  // the reviewer's name in local mode (no users); headers carry Latin-1 only, so percent-encoded
  if (user()) h["X-Slamdesk-User"] = encodeURIComponent(user());
  return h;
}

const editListeners: (() => void)[] = [];

/** Call `listener` after every change the server accepted (the Undo button reads what is newest). */
export function onEdit(listener: () => void) {
  editListeners.push(listener);
}

const withHeaders: Middleware = {
  onRequest({ request }) {
    for (const [k, v] of Object.entries(headers())) request.headers.set(k, v);
    return request;
  },
  onResponse({ request, response }) {
    if (request.method !== "GET" && response.ok) for (const l of editListeners) l();
    return response;
  },
};
const client = createClient<paths>({ baseUrl: "" });
client.use(withHeaders);

/** The answer's data, or an Error with the server's reason (SignInNeeded for a 401). */
async function ok<T>(call: Promise<{ data?: T; error?: unknown; response: Response }>): Promise<T> {
  const { data, error, response } = await call;
  if (!response.ok) {
    const d = (error as { detail?: unknown } | undefined)?.detail;
    const detail = d === undefined ? `${response.status} ${response.statusText}` : typeof d === "string" ? d : JSON.stringify(d);
    if (response.status === 401) throw new SignInNeeded(detail);
    throw new Error(detail);
  }
  return data as T;
}

const rec = (recording_id: number) => ({ params: { path: { recording_id } } });

/** Every row of a list endpoint: a list comes in pages (at most the server's default limit each,
 * X-Total-Count in the headers), fetched here one after the other to the end. */
async function every<T>(page: (offset: number) => Promise<{ data?: T[]; error?: unknown; response: Response }>): Promise<T[]> {
  const rows: T[] = [];
  for (;;) {
    const call = page(rows.length);
    const got = await ok(call);
    rows.push(...got);
    const total = Number((await call).response.headers.get("X-Total-Count") ?? rows.length);
    if (got.length === 0 || rows.length >= total) return rows;
  }
}
const recFrom = (recording_id: number) => (offset: number) => ({ params: { path: { recording_id }, query: { offset } } });

export const api = {
  me: () => ok(client.GET("/api/auth/me")),
  login: (name: string, password: string) => ok(client.POST("/api/auth/login", { body: { name, password } })),
  logout: () => ok(client.POST("/api/auth/logout")),
  projects: () => every((offset) => client.GET("/api/projects", { params: { query: { offset } } })),
  createProject: (name: string) => ok(client.POST("/api/projects", { body: { name } })),
  recordings: (project_id: number) =>
    every((offset) => client.GET("/api/projects/{project_id}/recordings", { params: { path: { project_id }, query: { offset } } })),
  jobs: (project_id: number) => every((offset) => client.GET("/api/jobs", { params: { query: { project_id, offset } } })),
  workers: () => every((offset) => client.GET("/api/workers", { params: { query: { offset } } })),
  cancel: (job_id: number) => ok(client.POST("/api/jobs/{job_id}/cancel", { params: { path: { job_id } } })),
  importPath: (project_id: number, path: string) =>
    ok(client.POST("/api/projects/{project_id}/recordings/import", { params: { path: { project_id } }, body: { path } })),
  loops: (recording_id: number, status?: "pending" | "accepted" | "rejected") =>
    every((offset) =>
      client.GET("/api/recordings/{recording_id}/loops", { params: { path: { recording_id }, query: { status, offset } } })),
  decide: (candidate_id: number, decision: "approve" | "reject", expected_status: string, reason = "") =>
    ok(client.POST("/api/loops/{candidate_id}/decision", {
      params: { path: { candidate_id } },
      body: { decision, expected_status: expected_status as S["Decision"]["expected_status"], reason },
    })),
  weakStretches: (rid: number) => every((o) => client.GET("/api/recordings/{recording_id}/weak-stretches", recFrom(rid)(o))),
  decideStretch: (stretch_id: number, status: "open" | "checked", expected_status: "open" | "checked", note = "") =>
    ok(client.POST("/api/weak-stretches/{stretch_id}/decision", {
      params: { path: { stretch_id } }, body: { status, expected_status, note },
    })),
  graph: (rid: number) => ok(client.GET("/api/recordings/{recording_id}/graph", rec(rid))),
  optimise: (rid: number) => ok(client.POST("/api/recordings/{recording_id}/optimise", rec(rid))),
  submaps: (rid: number) => every((o) => client.GET("/api/recordings/{recording_id}/submaps", recFrom(rid)(o))),
  landmarks: (recording_id: number) =>
    every((offset) => client.GET("/api/recordings/{recording_id}/landmarks", {
      params: { path: { recording_id }, query: { include_deleted: true, offset } },
    })),
  addLandmark: (rid: number, name: string, observations: ObservationIn[]) =>
    ok(client.POST("/api/recordings/{recording_id}/landmarks", { ...rec(rid), body: { name, observations } })),
  deleteLandmark: (landmark_id: number) =>
    ok(client.DELETE("/api/landmarks/{landmark_id}", { params: { path: { landmark_id } } })),
  restoreLandmark: (landmark_id: number) =>
    ok(client.POST("/api/landmarks/{landmark_id}/restore", { params: { path: { landmark_id } } })),
  updateLandmark: (landmark_id: number, body: LandmarkUpdate) =>
    ok(client.PATCH("/api/landmarks/{landmark_id}", { params: { path: { landmark_id } }, body })),
  graphChange: (rid: number) => ok(client.GET("/api/recordings/{recording_id}/graph/change", rec(rid))),
  viewer: () => ok(client.GET("/api/viewer")),
  viewerFocus: (body: S["ViewerFocus"]) => ok(client.POST("/api/viewer/focus", { body })),
  mapGeometry: (rid: number) => ok(client.GET("/api/recordings/{recording_id}/map.json", rec(rid))),
  targets: (rid: number) => every((o) => client.GET("/api/recordings/{recording_id}/targets", recFrom(rid)(o))),
  addTarget: (rid: number, body: S["TargetCreate"]) =>
    ok(client.POST("/api/recordings/{recording_id}/targets", { ...rec(rid), body })),
  moveTarget: (target_id: number, x: number, y: number) =>
    ok(client.PATCH("/api/targets/{target_id}", { params: { path: { target_id } }, body: { x, y } })),
  deleteTarget: (target_id: number) =>
    ok(client.DELETE("/api/targets/{target_id}", { params: { path: { target_id } } })),
  importTargets: (rid: number, csv: string, role: "control" | "check", name: string) =>
    ok(client.POST("/api/recordings/{recording_id}/targets/import", { ...rec(rid), body: { csv, role, name } })),
  spans: (rid: number) => every((o) => client.GET("/api/recordings/{recording_id}/spans", recFrom(rid)(o))),
  addSpan: (rid: number, body: S["SpanCreate"]) =>
    ok(client.POST("/api/recordings/{recording_id}/spans", { ...rec(rid), body })),
  deleteSpan: (span_id: number) => ok(client.DELETE("/api/spans/{span_id}", { params: { path: { span_id } } })),
  importSpans: (rid: number, csv: string, name: string) =>
    ok(client.POST("/api/recordings/{recording_id}/spans/import", { ...rec(rid), body: { csv, name } })),
  nextUndo: (rid: number) => ok(client.GET("/api/recordings/{recording_id}/undo", rec(rid))),
  undo: (rid: number, expected_event_id: number) =>
    ok(client.POST("/api/recordings/{recording_id}/undo", { ...rec(rid), body: { expected_event_id } })),
};

// What the calls answer (openapi-fetch's view of the schemas: a tuple there is an array here).
type Answer<F extends (...a: never[]) => Promise<unknown>> = Awaited<ReturnType<F>>;
export type Project = Answer<typeof api.projects>[number];
export type Recording = Answer<typeof api.recordings>[number];
export type Job = Answer<typeof api.jobs>[number];
export type LoopCandidate = Answer<typeof api.loops>[number];
export type SubmapInfo = Answer<typeof api.submaps>[number];
export type Landmark = Answer<typeof api.landmarks>[number];
export type GraphChange = Answer<typeof api.graphChange>;
export type Target = Answer<typeof api.targets>[number];
export type Span = Answer<typeof api.spans>[number];
export type WeakStretch = Answer<typeof api.weakStretches>[number];
export type MapGeometry = Answer<typeof api.mapGeometry>;
export type Graph = Answer<typeof api.graph>;
export type Me = Answer<typeof api.me>;
export type Undo = Answer<typeof api.nextUndo>;

/** Upload with progress (fetch has no upload progress; XHR does). */
export function upload(pid: number, file: File, onProgress: (f: number) => void): Promise<Job> {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", `/api/projects/${pid}/recordings/upload`);
    for (const [k, v] of Object.entries(headers())) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (e) => e.lengthComputable && onProgress(e.loaded / e.total);
    xhr.onload = () => {
      let body: { detail?: string } & Partial<Job> = {};
      try { body = JSON.parse(xhr.responseText); } catch { /* empty */ }
      if (xhr.status >= 200 && xhr.status < 300) resolve(body as Job);
      else reject(new Error(body.detail || `${xhr.status} ${xhr.statusText}`));
    };
    xhr.onerror = () => reject(new Error("upload failed: network error"));
    const form = new FormData();
    form.append("file", file);
    xhr.send(form);
  });
}
