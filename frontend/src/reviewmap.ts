// The review map: the occupancy map in a pan-and-zoom view (Leaflet, a flat CRS in map metres),
// with the trajectory, the loop candidates coloured by status, the weak stretches and the survey
// targets as layers.
// A click on a loop selects it in the review table; selecting one in the table brings it into view.
import L from "leaflet";
import type { LoopCandidate, MapGeometry, Target, WeakStretch } from "./api";
import { at, MapView, ROLE_COLOURS, tag } from "./mapview";

export interface MapNode { index: number; x: number; y: number }

const STATUS_COLOURS: Record<string, string> = { pending: "#e08a00", accepted: "#1a8f3a", rejected: "#c0262d" };

export class ReviewMap {
  private readonly view: MapView;
  private readonly trajectory = L.layerGroup();
  private readonly loops = L.layerGroup();
  private readonly stretches = L.layerGroup();
  private readonly targets = L.layerGroup();
  private lines = new Map<number, L.Polyline>();
  private markers = new Map<number, L.CircleMarker>();
  private picked: number | null = null;

  constructor(el: HTMLElement, private readonly onPick: (candidateId: number) => void) {
    this.view = new MapView(el, "review-map-image", { "trajectory": this.trajectory, "weak stretches": this.stretches,
      "targets": this.targets, "loop candidates": this.loops });
  }

  get map(): L.Map { return this.view.map; }

  /** Draw a recording: its map image and geometry, its nodes (the trajectory) and the layers. */
  show(recordingId: number, geometry: MapGeometry, nodes: MapNode[], loops: LoopCandidate[], stretches: WeakStretch[],
       targets: Target[]) {
    this.view.showImage(recordingId, geometry);
    this.trajectory.clearLayers();
    if (nodes.length > 1) L.polyline(nodes.map((n) => at(n.x, n.y)), { color: "#2060d0", weight: 2 }).addTo(this.trajectory);
    this.stretches.clearLayers();
    for (const w of stretches) {
      if (w.path.length < 2) continue;
      L.polyline(w.path.map(([x, y]) => at(x, y)), { color: w.status === "open" ? "#ff9600" : "#999", weight: 7, opacity: 0.55 })
        .bindTooltip(`weak stretch ${w.id}: ${w.length_m.toFixed(1)} m, ${w.status}`).addTo(this.stretches);
    }
    this.targets.clearLayers();
    for (const t of targets) {
      if (!t.located || t.x === null || t.y === null) continue;  // surveyed only: not in the map yet
      const mark = L.circleMarker(at(t.x, t.y), { radius: 5, weight: 2, color: ROLE_COLOURS[t.role] ?? "#555",
        fillOpacity: 0.8, className: "target-mark" }).bindTooltip(`${t.name} (${t.role})`, { permanent: false });
      tag(mark, "data-target", t.name);
      mark.addTo(this.targets);
    }
    this.setLoops(nodes, loops);
  }

  /** The loop candidates as lines between their nodes, coloured by status. */
  setLoops(nodes: MapNode[], loops: LoopCandidate[]) {
    const byIndex = new Map(nodes.map((n) => [n.index, n]));
    this.loops.clearLayers();
    this.lines.clear();
    this.markers.clear();
    for (const c of loops) {
      const a = byIndex.get(c.node_a), b = byIndex.get(c.node_b);
      if (!a || !b) continue;
      const line = L.polyline([at(a.x, a.y), at(b.x, b.y)], { color: STATUS_COLOURS[c.status] ?? "#555", weight: 3 })
        .bindTooltip(`candidate ${c.id} (${c.method}, ${c.status})`);
      line.on("click", () => this.onPick(c.id));
      // a loop joins two visits of the same place: its line is often a few centimetres long, so a
      // marker at its middle is what the reviewer sees and clicks
      const hit = L.circleMarker(at((a.x + b.x) / 2, (a.y + b.y) / 2), { radius: 6, weight: 2, color: STATUS_COLOURS[c.status] ?? "#555",
        fillOpacity: 0.35, className: "loop-hit" }).bindTooltip(`candidate ${c.id} (${c.method}, ${c.status})`);
      hit.on("click", () => this.onPick(c.id));
      this.markers.set(c.id, hit);
      for (const l of [hit, line]) {
        tag(l, "data-candidate-id", String(c.id));
        l.addTo(this.loops);
      }
      this.lines.set(c.id, line);
    }
    this.highlight();
  }

  /** Highlight a candidate and, unless it is in view, pan to it. */
  select(candidateId: number) {
    this.picked = candidateId;
    this.highlight();
    const mark = this.markers.get(candidateId);
    if (mark && !this.map.getBounds().contains(mark.getLatLng())) this.map.panTo(mark.getLatLng());
  }

  private highlight() {
    for (const [id, line] of this.lines) {
      const on = id === this.picked;
      line.setStyle({ weight: on ? 7 : 3 });
      this.markers.get(id)?.setRadius(on ? 11 : 6).setStyle({ weight: on ? 4 : 2 });
      if (on) {
        line.bringToFront();
        this.markers.get(id)?.bringToFront();
      }
    }
  }
}
