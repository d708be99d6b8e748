// Typed calls to the slamdesk API.

export interface Project { id: number; name: string; description: string; created_at: string }
export interface Recording {
  id: number; project_id: number; name: string; source_path: string; source_format: string;
  summary: { horizontal_scans?: number; horizontal_beams?: number; duration_s?: number; [k: string]: unknown };
}
export interface Job {
  id: number; project_id: number; recording_id: number | null; status: string; stage: string | null;
  stages: string[]; finished_stages: string[]; fraction: number; message: string; error: string | null;
}

export interface LoopCandidate {
  id: number; recording_id: number; node_a: number; node_b: number; method: string; status: string;
  image_score: number | null; match_score: number | null; icp_fitness: number | null; icp_rmse: number | null;
  time_gap: number | null; evidence: { matched_fraction?: number; correction_m?: number; held_for_review?: string; [k: string]: unknown };
  decided_by: string | null; decided_at: string | null; reason: string | null;
}
export interface SubmapInfo { index: number; resolution: number; origin: [number, number]; width: number; height: number }
export interface Observation { node_index: number; submap_index: number | null; x_local: number; y_local: number }
export interface Landmark {
  id: number; name: string; kind: string; x: number | null; y: number | null; deleted: boolean;
  surveyed_x: number | null; surveyed_y: number | null; surveyed_z: number | null;
  observations: Observation[];
}
export type ObservationIn = { submap_index: number; x: number; y: number } | { node_index: number; x_local: number; y_local: number };
export interface LandmarkUpdate {
  name?: string; surveyed?: [number, number, number]; clear_surveyed?: boolean; observations?: ObservationIn[];
}
export interface GraphChange {
  before_version: number; after_version: number; scans: number; mean_m: number; p95_m: number; max_m: number;
  max_at: [number, number] | null; max_rotation_deg: number;
}
export interface Target {
  id: number; name: string; role: string; source: string; located: boolean; x: number | null; y: number | null;
  z: number | null; node_index: number | null; surveyed: [number, number, number] | null; created_by: string;
}
export interface Span {
  id: number; name: string; target_a: string; target_b: string; horizontal_m: number | null;
  distance_3d_m: number | null; reference_m: number | null; reference_source: string; reference_kind: string;
  tolerance_m: number; error_m: number | null; error_pct: number | null; passed: boolean | null; graph_version: number;
  weak_stretches: number[]; verified_by_map: boolean | null;
}
export interface WeakStretch {
  id: number; recording_id: number; first_scan: number; last_scan: number; reasons: string[]; explanation: string[];
  length_m: number; direction_deg: number | null; information: number | null; failed_fraction: number; spread_m: number;
  status: "open" | "checked"; decided_by: string | null; decided_at: string | null; note: string | null; advice: string;
  path: [number, number][];
}
export interface MapGeometry { origin: [number, number]; resolution: number; width: number; height: number }
export interface GraphNode { index: number; scan_index: number; x: number; y: number; theta: number }
export interface Graph { recording_id: number; version: number; nodes: GraphNode[]; edges: { kind: string }[] }

export interface Me { name: string; role: "viewer" | "reviewer" | "admin"; mode: "session" | "token" | "local" }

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

async function call<T>(method: string, url: string, body?: unknown): Promise<T> {
  const res = await fetch(url, {
    method,
    headers: headers(body === undefined ? {} : { "Content-Type": "application/json" }),
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  if (!res.ok) {
    let detail = `${res.status} ${res.statusText}`;
    try {
      const j = await res.json();
      detail = typeof j.detail === "string" ? j.detail : JSON.stringify(j.detail);
    } catch { /* not JSON */ }
    if (res.status === 401) throw new SignInNeeded(detail);
    throw new Error(detail);
  }
  return res.status === 204 ? (undefined as T) : ((await res.json()) as T);
}

export const api = {
  me: () => call<Me>("GET", "/api/auth/me"),
  login: (name: string, password: string) => call<Me>("POST", "/api/auth/login", { name, password }),
  logout: () => call<void>("POST", "/api/auth/logout"),
  projects: () => call<Project[]>("GET", "/api/projects"),
  createProject: (name: string) => call<Project>("POST", "/api/projects", { name }),
  recordings: (pid: number) => call<Recording[]>("GET", `/api/projects/${pid}/recordings`),
  jobs: (pid: number) => call<Job[]>("GET", `/api/jobs?project_id=${pid}`),
  cancel: (jid: number) => call<Job>("POST", `/api/jobs/${jid}/cancel`),
  importPath: (pid: number, path: string) =>
    call<Job>("POST", `/api/projects/${pid}/recordings/import`, { path }),
  loops: (rid: number, status?: string) =>
    call<LoopCandidate[]>("GET", `/api/recordings/${rid}/loops${status ? `?status=${status}` : ""}`),
  decide: (cid: number, decision: "approve" | "reject", expected_status: string, reason = "") =>
    call<LoopCandidate>("POST", `/api/loops/${cid}/decision`, { decision, expected_status, reason }),
  weakStretches: (rid: number) => call<WeakStretch[]>("GET", `/api/recordings/${rid}/weak-stretches`),
  decideStretch: (id: number, status: "open" | "checked", expected_status: string, note = "") =>
    call<WeakStretch>("POST", `/api/weak-stretches/${id}/decision`, { status, expected_status, note }),
  graph: (rid: number) => call<Graph>("GET", `/api/recordings/${rid}/graph`),
  optimise: (rid: number) => call<Job>("POST", `/api/recordings/${rid}/optimise`),
  submaps: (rid: number) => call<SubmapInfo[]>("GET", `/api/recordings/${rid}/submaps`),
  landmarks: (rid: number) => call<Landmark[]>("GET", `/api/recordings/${rid}/landmarks?include_deleted=true`),
  addLandmark: (rid: number, name: string, clicks: ObservationIn[]) =>
    call<Landmark>("POST", `/api/recordings/${rid}/landmarks`, { name, observations: clicks }),
  deleteLandmark: (id: number) => call<Landmark>("DELETE", `/api/landmarks/${id}`),
  restoreLandmark: (id: number) => call<Landmark>("POST", `/api/landmarks/${id}/restore`),
  updateLandmark: (id: number, body: LandmarkUpdate) => call<Landmark>("PATCH", `/api/landmarks/${id}`, body),
  graphChange: (rid: number) => call<GraphChange>("GET", `/api/recordings/${rid}/graph/change`),
  viewer: () => call<{ url: string | null }>("GET", "/api/viewer"),
  viewerFocus: (body: { recording_id: number; candidate_id?: number | null; landmark_id?: number | null }) =>
    call<{ recording_id: number; candidate_id: number | null; at: [number, number] | null }>("POST", "/api/viewer/focus", body),
  mapGeometry: (rid: number) => call<MapGeometry>("GET", `/api/recordings/${rid}/map.json`),
  targets: (rid: number) => call<Target[]>("GET", `/api/recordings/${rid}/targets`),
  addTarget: (rid: number, body: { name: string; role?: string; x?: number; y?: number; z?: number }) =>
    call<Target>("POST", `/api/recordings/${rid}/targets`, body),
  moveTarget: (id: number, x: number, y: number) => call<Target>("PATCH", `/api/targets/${id}`, { x, y }),
  deleteTarget: (id: number) => call<void>("DELETE", `/api/targets/${id}`),
  importTargets: (rid: number, csv: string, role: string, name: string) =>
    call<Target[]>("POST", `/api/recordings/${rid}/targets/import`, { csv, role, name }),
  spans: (rid: number) => call<Span[]>("GET", `/api/recordings/${rid}/spans`),
  addSpan: (rid: number, body: { a: string; b: string; name?: string; reference?: number }) =>
    call<Span>("POST", `/api/recordings/${rid}/spans`, body),
  deleteSpan: (id: number) => call<void>("DELETE", `/api/spans/${id}`),
  importSpans: (rid: number, csv: string, name: string) =>
    call<Span[]>("POST", `/api/recordings/${rid}/spans/import`, { csv, name }),
};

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
