"""The accuracy report: the spans against their references in the style of the paper's Table I,
a summary (mean, RMSE, max), the map with the targets drawn on it, the loop edges' residuals and
how the loops were decided. Written as JSON, CSV and a self-contained HTML page; it records the
graph version it was made from, so it can be made again from the database."""

from __future__ import annotations

import base64
import csv
import html
import io
import json
from dataclasses import dataclass, field

import cv2
import numpy as np

from .spans import SpanResult, summarise


@dataclass
class ReportTarget:
    name: str
    role: str
    map_xyz: list[float] | None
    surveyed_xyz: list[float] | None
    error_m: float | None = None  # check points in a surveyed frame: |map - surveyed| in the plane


@dataclass
class ReportInputs:
    project: str
    recording: str
    recording_id: int
    graph_version: int
    created_at: str
    targets: list[ReportTarget]
    spans: list[SpanResult]
    loops: dict  # counts: auto_accepted, approved, rejected, pending, visual, lidar
    loop_edges: list[dict]  # {candidate, node_from, node_to, method, residual, decided_by}
    map_image: np.ndarray | None = None  # occupancy image, row 0 at the top (largest y)
    map_origin: tuple[float, float] = (0.0, 0.0)  # world (x, y) of its lower-left corner
    map_resolution: float = 0.05
    frame: str = "map"  # "survey" when >= 2 control points put the map in the survey frame
    # where the map is unsure: {id, first_scan, last_scan, reasons, explanation, length_m,
    # direction_deg, status, path [[x, y], ...]}
    weak_stretches: list[dict] = field(default_factory=list)
    meta: dict = field(default_factory=dict)


def build_report(r: ReportInputs) -> dict:
    summary = summarise(r.spans)
    tol = r.spans[0].tolerance_m if r.spans else 0.05
    summary["tolerance_m"] = tol
    summary["all_within_tolerance"] = bool(summary["with_reference"]) and summary["failed"] == 0
    summary["within_2cm"] = sum(1 for s in r.spans if s.error_m is not None and abs(s.error_m) <= 0.02)
    checks = [t.error_m for t in r.targets if t.role == "check" and t.error_m is not None]
    return {
        "project": r.project, "recording": r.recording, "recording_id": r.recording_id,
        "graph_version": r.graph_version, "created_at": r.created_at, "frame": r.frame,
        "summary": summary,
        "spans": [s.to_dict() for s in r.spans],
        "targets": [t.__dict__ for t in r.targets],
        "check_points": {"count": len(checks), "rmse_m": float(np.sqrt(np.mean(np.square(checks)))) if checks else None,
                         "max_m": float(np.max(checks)) if checks else None},
        "loops": r.loops,
        "loop_edges": r.loop_edges,
        "weak_stretches": [{k: v for k, v in w.items() if k != "path"} for w in r.weak_stretches],
        **r.meta,
    }


SPAN_COLUMNS = ["name", "target_a", "target_b", "reference_kind", "reference_m", "horizontal_m", "distance_3d_m",
                "error_m", "error_pct", "tolerance_m", "passed", "verified_by_map"]


def report_csv(report: dict) -> str:
    """One row per span (Table I), then the summary as comment lines."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SPAN_COLUMNS)
    for s in report["spans"]:
        w.writerow(["" if s[c] is None else (f"{s[c]:.4f}" if isinstance(s[c], float) else s[c]) for c in SPAN_COLUMNS])
    sm = report["summary"]
    buf.write(f"# recording {report['recording']} (id {report['recording_id']}), graph version "
              f"{report['graph_version']}, {report['created_at']}\n")
    for k in ("mean_error_m", "rmse_m", "max_abs_error_m"):
        if sm[k] is not None:
            buf.write(f"# {k} {sm[k]:.4f}\n")
    buf.write(f"# passed {sm['passed']} of {sm['with_reference']} within {sm['tolerance_m']} m\n")
    for w in report.get("weak_stretches", []):
        buf.write(f"# weak stretch {w['id']} ({w['status']}): scans {w['first_scan']}-{w['last_scan']}, "
                  f"{w['length_m']:.1f} m, {', '.join(w['reasons'])}\n")
    return buf.getvalue()


def draw_targets(r: ReportInputs, max_px: int = 1400) -> np.ndarray | None:
    """The map (BGR) with every located target drawn and named, spans as lines (green within
    tolerance, red outside, grey without a reference)."""
    if r.map_image is None:
        return None
    img = cv2.cvtColor(r.map_image, cv2.COLOR_GRAY2BGR)
    h = img.shape[0]

    def px(xy):
        return (int(round((xy[0] - r.map_origin[0]) / r.map_resolution)),
                int(round(h - 1 - (xy[1] - r.map_origin[1]) / r.map_resolution)))

    for w in r.weak_stretches:
        pts = np.array([px(q) for q in w.get("path", [])], np.int32)
        if len(pts) >= 2:
            cv2.polylines(img, [pts], False, (0, 165, 255), 4, cv2.LINE_AA)
        if len(pts):
            cv2.putText(img, f"weak {w['id']}", (int(pts[0][0]) + 6, int(pts[0][1]) + 14), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, (0, 120, 230), 1, cv2.LINE_AA)
    where = {t.name: t.map_xyz for t in r.targets if t.map_xyz is not None}
    for s in r.spans:
        if s.target_a in where and s.target_b in where:
            colour = (150, 150, 150) if s.passed is None else ((40, 160, 40) if s.passed else (30, 30, 220))
            cv2.line(img, px(where[s.target_a]), px(where[s.target_b]), colour, 1, cv2.LINE_AA)
    for t in r.targets:
        if t.map_xyz is None:
            continue
        colour = {"control": (200, 60, 0), "check": (0, 140, 255)}.get(t.role, (160, 0, 160))
        c = px(t.map_xyz)
        cv2.circle(img, c, 5, colour, 2, cv2.LINE_AA)
        cv2.putText(img, t.name, (c[0] + 6, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    scale = max(img.shape[:2]) / max_px
    if scale > 1:
        img = cv2.resize(img, (int(img.shape[1] / scale), int(img.shape[0] / scale)), interpolation=cv2.INTER_AREA)
    return img


def _plain(v, digits=3, signed=False) -> str:
    """A table cell as text: '-' for nothing, pass / FAIL, numbers to `digits` (signed errors)."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "pass" if v else "FAIL"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def _fmt(v, digits=3, pct=False) -> str:
    """The same for the HTML page."""
    if v is None:
        return "&ndash;"
    if v is False:
        return "<b>fail</b>"
    return _plain(v, digits, pct)


def _verified(span: dict) -> str:
    """'not verified' with the stretches a span crosses, 'verified', or '-' if not located."""
    v = span.get("verified_by_map")
    if v is None:
        return "-"
    return "verified" if v else "not verified (weak " + ", ".join(str(i) for i in span["weak_stretches"]) + ")"


def report_html(report: dict, map_bgr: np.ndarray | None) -> str:
    """A self-contained page: everything inline (the map as a data: PNG), no network needed."""
    e = html.escape
    sm = report["summary"]
    rows = "".join(
        f"<tr class='{'fail' if s['passed'] is False else ''}'><td>{e(s['name'])}</td><td>{e(s['target_a'])}&ndash;"
        f"{e(s['target_b'])}</td><td>{_fmt(s['reference_m'], 4)}</td><td>{_fmt(s['distance_3d_m'], 4)}</td>"
        f"<td>{_fmt(s['horizontal_m'], 4)}</td><td>{e(s['reference_kind'])}</td><td>{_fmt(s['error_m'], 4, True)}</td>"
        f"<td>{_fmt(s['error_pct'], 2, True)}</td><td>{_fmt(s['passed'])}</td><td>{_verified(s)}</td></tr>"
        for s in report["spans"])
    weak = report.get("weak_stretches", [])
    weak_rows = "".join(
        f"<tr><td>{w['id']}</td><td>{w['first_scan']}&ndash;{w['last_scan']}</td><td>{w['length_m']:.1f}</td>"
        f"<td>{e('; '.join(w.get('explanation') or w['reasons']))}</td><td>{e(w['status'])}</td></tr>" for w in weak)
    weak_html = ("<p>The scans fixed the whole trajectory: no weak stretch.</p>" if not weak else
                 f"<p>{len(weak)} stretch(es) of the trajectory the scans did not fix; a span across an open one is "
                 "<b>not verified by the map</b>: tie it down with a landmark or a control point.</p>"
                 "<table><tr><th>stretch</th><th>scans</th><th>length (m)</th><th>why</th><th>status</th></tr>"
                 f"{weak_rows}</table>")
    img = ""
    if map_bgr is not None:
        ok, png = cv2.imencode(".png", map_bgr)
        img = f"<img alt='map with targets' src='data:image/png;base64,{base64.b64encode(png.tobytes()).decode()}'>"
    lp = report["loops"]
    edges = "".join(f"<tr><td>{x['candidate']}</td><td>{x['node_from']}&ndash;{x['node_to']}</td><td>{e(str(x['method']))}"
                    f"</td><td>{e(str(x['decided_by'] or 'auto'))}</td><td>{_fmt(x['residual'], 2)}</td></tr>"
                    for x in report["loop_edges"])
    verdict = ("all spans within the tolerance" if sm["all_within_tolerance"] else
               f"{sm['failed']} span(s) outside the tolerance" if sm["with_reference"] else "no reference distances yet")

    def num(k, unit="m", d=4):
        return "&ndash;" if sm[k] is None else f"{sm[k]:.{d}f} {unit}"

    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Accuracy report: {e(report['recording'])}</title>
<style>
body {{ font: 14px/1.4 system-ui, sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; }} td, th {{ border: 1px solid #bbb; padding: 3px 8px; text-align: right; }}
th {{ background: #eee; }} td:first-child, td:nth-child(2) {{ text-align: left; }} tr.fail td {{ background: #fde2e2; }}
img {{ max-width: 100%; border: 1px solid #ccc; }} .verdict {{ font-size: 1.2em; font-weight: bold; }}
</style></head><body>
<h1>Accuracy report</h1>
<p>Project <b>{e(report['project'])}</b>, recording <b>{e(report['recording'])}</b> (id {report['recording_id']}),
graph version <b>{report['graph_version']}</b>, made {e(report['created_at'])}; coordinates in the {e(report['frame'])} frame.</p>
<p class="verdict">{e(verdict)} ({sm['passed']} of {sm['with_reference']} within {sm['tolerance_m'] * 100:.0f} cm;
{sm['within_2cm']} within 2 cm)</p>
<p>Mean error {num('mean_error_m')}, RMSE {num('rmse_m')}, largest {num('max_abs_error_m')}.</p>
<table><tr><th>span</th><th>targets</th><th>reference (m)</th><th>3D (m)</th><th>horizontal (m)</th><th>kind</th>
<th>error (m)</th><th>error (%)</th><th>&plusmn;{sm['tolerance_m'] * 100:.0f} cm</th><th>map</th></tr>{rows}</table>
<h2>Where the map is unsure</h2>{weak_html}
<h2>Map</h2>{img}
<h2>Loops</h2>
<p>{lp.get('auto_accepted', 0)} accepted automatically, {lp.get('approved', 0)} approved and {lp.get('rejected', 0)}
rejected by a reviewer, {lp.get('pending', 0)} pending.</p>
<table><tr><th>candidate</th><th>nodes</th><th>found by</th><th>decided by</th><th>residual (Mahalanobis)</th></tr>{edges}</table>
<script type="application/json" id="report">{e(json.dumps(report))}</script>
</body></html>
"""


def _latin1(text: str) -> str:
    """The PDF's core fonts (Helvetica) cover Latin-1: anything else is shown as '?'."""
    return str(text).replace("\u2013", "-").replace("\u2014", "-").encode("latin-1", "replace").decode("latin-1")


def report_pdf(report: dict, map_bgr: np.ndarray | None) -> bytes:
    """The report as an A4 PDF (fpdf2): the verdict and summary, the Table I rows (failures
    shaded), the map with the targets, the loops and their residuals."""
    from fpdf import FPDF
    from fpdf.fonts import FontFace

    sm, lp = report["summary"], report["loops"]
    pdf = FPDF(orientation="P", unit="mm", format="A4")
    pdf.set_auto_page_break(True, margin=15)
    pdf.set_title(_latin1(f"Accuracy report: {report['recording']}"))
    pdf.set_creator("slamdesk")
    pdf.add_page()
    pdf.set_font("Helvetica", "B", 16)
    pdf.cell(0, 10, "Accuracy report", new_x="LMARGIN", new_y="NEXT")
    pdf.set_font("Helvetica", size=10)
    pdf.multi_cell(0, 5, _latin1(
        f"Project {report['project']}, recording {report['recording']} (id {report['recording_id']}), graph version "
        f"{report['graph_version']}, made {report['created_at']}; coordinates in the {report['frame']} frame."),
        new_x="LMARGIN", new_y="NEXT")
    verdict = ("All spans within the tolerance" if sm["all_within_tolerance"] else
               f"{sm['failed']} span(s) outside the tolerance" if sm["with_reference"] else "No reference distances yet")
    pdf.ln(2)
    pdf.set_font("Helvetica", "B", 12)
    pdf.multi_cell(0, 6, _latin1(f"{verdict}: {sm['passed']} of {sm['with_reference']} within "
                                 f"{sm['tolerance_m'] * 100:.0f} cm, {sm['within_2cm']} within 2 cm."),
                   new_x="LMARGIN", new_y="NEXT")
    pdf.set_font("Helvetica", size=10)

    def num(k):
        return "-" if sm[k] is None else f"{sm[k]:.4f} m"

    pdf.multi_cell(0, 5, f"Mean error {num('mean_error_m')}, RMSE {num('rmse_m')}, largest {num('max_abs_error_m')}.",
                   new_x="LMARGIN", new_y="NEXT")
    pdf.ln(2)

    f = _plain
    pdf.set_font("Helvetica", size=8)
    fail = FontFace(fill_color=(253, 226, 226))
    head = ("span", "targets", "reference (m)", "3D (m)", "horizontal (m)", "kind", "error (m)", "error (%)",
            f"+-{sm['tolerance_m'] * 100:.0f} cm", "map")
    with pdf.table(col_widths=(26, 20, 18, 16, 18, 12, 17, 15, 12, 26), text_align="RIGHT",
                   headings_style=FontFace(emphasis="BOLD", fill_color=(235, 235, 235))) as table:
        row = table.row()
        for h in head:
            row.cell(h)
        for s in report["spans"]:
            style = fail if s["passed"] is False else None
            row = table.row()
            for v in (_latin1(s["name"]), _latin1(f"{s['target_a']}-{s['target_b']}"), f(s["reference_m"]),
                      f(s["distance_3d_m"]), f(s["horizontal_m"]), s["reference_kind"], f(s["error_m"], 4, True),
                      f(s["error_pct"], 2, True), f(s["passed"]), _verified(s)):
                row.cell(v, style=style)
    weak = report.get("weak_stretches", [])
    pdf.ln(3)
    pdf.set_font("Helvetica", "B", 12)
    pdf.cell(0, 8, "Where the map is unsure", new_x="LMARGIN", new_y="NEXT")
    pdf.set_font("Helvetica", size=10)
    pdf.multi_cell(0, 5, "The scans fixed the whole trajectory: no weak stretch." if not weak else
                   f"{len(weak)} stretch(es) the scans did not fix; a span across an open one is not verified by "
                   "the map: tie it down with a landmark or a control point.", new_x="LMARGIN", new_y="NEXT")
    if weak:
        pdf.set_font("Helvetica", size=8)
        with pdf.table(col_widths=(15, 25, 20, 100, 20), text_align="LEFT",
                       headings_style=FontFace(emphasis="BOLD", fill_color=(235, 235, 235))) as table:
            row = table.row()
            for h in ("stretch", "scans", "length (m)", "why", "status"):
                row.cell(h)
            for w in weak:
                row = table.row()
                for v in (str(w["id"]), f"{w['first_scan']}-{w['last_scan']}", f"{w['length_m']:.1f}",
                          _latin1("; ".join(w.get("explanation") or w["reasons"])), w["status"]):
                    row.cell(v)
    if map_bgr is not None:
        ok, png = cv2.imencode(".png", map_bgr)
        h, w = map_bgr.shape[:2]
        width = 180.0 if w >= h else 180.0 * w / h
        if pdf.get_y() + width * h / w > pdf.h - 15:
            pdf.add_page()
        pdf.set_font("Helvetica", "B", 12)
        pdf.cell(0, 8, "Map with the targets", new_x="LMARGIN", new_y="NEXT")
        pdf.image(io.BytesIO(png.tobytes()), w=min(width, 180.0))
    pdf.ln(3)
    pdf.set_font("Helvetica", "B", 12)
    pdf.cell(0, 8, "Loops", new_x="LMARGIN", new_y="NEXT")
    pdf.set_font("Helvetica", size=10)
    pdf.multi_cell(0, 5, f"{lp.get('auto_accepted', 0)} accepted automatically, {lp.get('approved', 0)} approved and "
                         f"{lp.get('rejected', 0)} rejected by a reviewer, {lp.get('pending', 0)} pending.",
                   new_x="LMARGIN", new_y="NEXT")
    if report["loop_edges"]:
        pdf.set_font("Helvetica", size=8)
        with pdf.table(col_widths=(25, 35, 30, 40, 40), text_align="RIGHT",
                       headings_style=FontFace(emphasis="BOLD", fill_color=(235, 235, 235))) as table:
            row = table.row()
            for h in ("candidate", "nodes", "found by", "decided by", "residual (Mahalanobis)"):
                row.cell(h)
            for x in report["loop_edges"]:
                row = table.row()
                for v in (str(x["candidate"]), f"{x['node_from']}-{x['node_to']}", _latin1(str(x["method"])),
                          _latin1(str(x["decided_by"] or "auto")), f(x["residual"], 2)):
                    row.cell(v)
    return bytes(pdf.output())
