// The survey panel: targets (clicked on the map, or imported), spans with reference distances,
// measuring on the map (pan and zoom, mapview.ts), the weak stretches drawn, the accuracy report
// and its exports.
import L from "leaflet";
import { api, type MapGeometry, type Recording, type Target, type WeakStretch } from "./api";
import { at, MapView, ROLE_COLOURS, tag } from "./mapview";
import { $, cell, fmt, showError } from "./dom";
import { onJobEnd } from "./jobs";
import { onUndone } from "./undobutton";

let surveying: Recording | null = null;
let geometry: MapGeometry | null = null;
let targets: Target[] = [];
let stretches: WeakStretch[] = [];  // drawn on the survey map
let measured: { x: number; y: number }[] = [];
const layers = { targets: L.layerGroup(), "weak stretches": L.layerGroup(), measure: L.layerGroup() };
let view: MapView | null = null;  // made when the survey first opens (Leaflet needs a laid-out element)

export function closeSurvey() {
  surveying = null;
  $("#survey-panel").hidden = true;
}

export async function openSurvey(r: Recording) {
  surveying = r;
  $("#survey-panel").hidden = false;
  $("#survey-title").textContent = `Survey: ${r.name}`;
  geometry = await api.mapGeometry(r.id);
  if (!view) {
    view = new MapView($("#survey-map"), "survey-map-image", layers);
    view.map.on("click", (ev: L.LeafletMouseEvent) => { clicked(ev.latlng.lng, ev.latlng.lat).catch(showError); });
  }
  view.showImage(r.id, geometry);
  $("#survey-map").dataset.recording = String(r.id);
  for (const [id, file] of [["export-csv", "report.csv"], ["report-html", "report.html"], ["report-pdf", "report.pdf"], ["report-json", "report"]]) {
    const a = $<HTMLAnchorElement>(`#${id}`);
    a.href = `/api/recordings/${r.id}/${file}`;
    if (id === "export-csv") a.download = `${r.name}-spans.csv`;
    if (id === "report-pdf") a.download = `${r.name}-report.pdf`;
  }
  measured = [];
  await loadSurvey();
}

/** The targets placed in the map, the weak stretches under them, the points being measured. */
function drawPins() {
  for (const layer of Object.values(layers)) layer.clearLayers();
  if (!view) return;
  for (const w of stretches) {
    if (w.path.length < 2) continue;
    const line = L.polyline(w.path.map(([x, y]) => at(x, y)), { className: `stretch ${w.status}`,
      color: w.status === "open" ? "#f29900" : "#80868b", weight: w.status === "open" ? 6 : 3, opacity: 0.75,
      dashArray: w.status === "open" ? undefined : "4 4", interactive: true })
      .bindTooltip(`weak stretch ${w.id} (${w.status}): ${w.explanation.join("; ")}`);
    tag(line, "data-stretch-id", String(w.id));
    line.addTo(layers["weak stretches"]);
  }
  const pin = (x: number, y: number, cls: string, label: string, colour: string) => {
    const mark = L.circleMarker(at(x, y), { radius: 5, weight: 2, color: colour, fillOpacity: 0.6,
      className: `pin ${cls}` }).bindTooltip(label, { permanent: true, direction: "right", className: "pin-label" });
    tag(mark, "data-name", label);
    return mark;
  };
  for (const t of targets) {
    if (t.located && t.x !== null && t.y !== null) pin(t.x, t.y, t.role, t.name, ROLE_COLOURS[t.role] ?? "#555").addTo(layers.targets);
  }
  measured.forEach((m, k) => pin(m.x, m.y, "measure", k === 0 ? "A" : "B", "#d93025").addTo(layers.measure));
  if (measured.length === 2) {
    L.polyline(measured.map((m) => at(m.x, m.y)), { color: "#d93025", weight: 2, interactive: false }).addTo(layers.measure);
  }
}

/** A click on the map at map (x, y): place the chosen target there, or a point of the measure. */
async function clicked(x: number, y: number) {
  if (!surveying || !geometry) return;
  const mode = (document.querySelector("input[name=map-mode]:checked") as HTMLInputElement).value;
  if (mode === "place") {
    const id = Number($<HTMLSelectElement>("#place-target").value);
    if (!id) return showError("pick the target to place first");
    await api.moveTarget(id, x, y);
    await loadSurvey();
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
}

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
    const role = $<HTMLSelectElement>("#targets-role").value === "control" ? "control" : "check";
    await api.importTargets(surveying.id, text, role, name);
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

/** The recording open in the survey panel, if any. */
export const surveyRecording = () => surveying;

onUndone((rid) => { if (surveying?.id === rid) loadSurvey().catch(showError); });
onJobEnd((job) => {
  if (surveying && job.recording_id === surveying.id) loadSurvey().catch(showError);
});
