// A recording's occupancy map in a pan-and-zoom view (Leaflet with a flat CRS in map metres:
// lat = y north, lng = x east), the base of the review map and the survey map: the map image
// fitted once per recording, the layers in a control, a scale bar.
import L from "leaflet";
import "leaflet/dist/leaflet.css";
import type { MapGeometry } from "./api";

/** A survey target's colour by its role, on either map. */
export const ROLE_COLOURS: Record<string, string> = { control: "#c5221f", check: "#e37400", clicked: "#0b57d0" };

/** Map metres (x east, y north) as Leaflet's flat coordinates. */
export const at = (x: number, y: number): L.LatLngTuple => [y, x];

/** Tag a layer's element once it exists (a path has none until the map has a view). */
export function tag(layer: L.Path, name: string, value: string) {
  layer.on("add", () => layer.getElement()?.setAttribute(name, value));
}

export class MapView {
  readonly map: L.Map;
  private image: L.ImageOverlay | null = null;
  private framed: number | null = null;  // the recording the view was last fitted to

  constructor(el: HTMLElement, private readonly imageClass: string, layers: Record<string, L.LayerGroup>) {
    this.map = L.map(el, { crs: L.CRS.Simple, minZoom: -6, maxZoom: 6, zoomSnap: 0.25, attributionControl: false,
      inertia: false });  // a survey map stays where it is dropped
    for (const layer of Object.values(layers)) layer.addTo(this.map);
    L.control.layers(undefined, layers, { collapsed: false }).addTo(this.map);
    L.control.scale({ imperial: false, maxWidth: 150 }).addTo(this.map);
  }

  /** The recording's map image (re-read: it is re-rendered after each optimisation); a new
   * recording is fitted into view, the same one stays where the reviewer left it. */
  showImage(recordingId: number, g: MapGeometry) {
    const bounds = L.latLngBounds(at(g.origin[0], g.origin[1]),
      at(g.origin[0] + g.width * g.resolution, g.origin[1] + g.height * g.resolution));
    if (this.framed !== recordingId) {
      this.map.invalidateSize();
      this.map.fitBounds(bounds);
      this.framed = recordingId;
    }
    this.image?.remove();
    this.image = L.imageOverlay(`/api/recordings/${recordingId}/map.png?t=${Date.now()}`, bounds,
      { className: this.imageClass }).addTo(this.map);
    this.image.bringToBack();
  }
}
