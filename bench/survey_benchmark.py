"""Spans between the simulated survey targets, measured in the map after optimisation, against
their surveyed distances (the issue's bar: every span within 5 cm; aim 2 cm).

    .venv/bin/python bench/survey_benchmark.py [--world builtin:office-loop] [--recording DIR] [--map DIR]
                                               [--out DIR] [--seed N]

Without --recording it simulates the world (seed 1); without --map it runs `slamdesk map` on it.
The targets.csv of the ground truth is imported through the API as check points; each target is
then located where the map puts it (the point in the base frame of the vertical scan that
passed it, out through that scan's estimated pose: what a perfect click in the cloud gives);
every pair is a span. Prints the table, the summary, and writes the report (JSON, CSV, HTML) to
--out (default out/survey-<world>)."""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select

from slamdesk.api.app import create_app
from slamdesk.recording import read_recording
from slamdesk.recording.simulator.truth import target_in_map
from slamdesk.store import Store, repo
from slamdesk.store import models as m


def run(*args) -> None:
    subprocess.run([sys.executable, "-m", "slamdesk.cli", *map(str, args)], check=True, stdout=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="builtin:office-loop")
    ap.add_argument("--recording", type=Path)
    ap.add_argument("--map", type=Path, help="a `slamdesk map` output folder (project.sqlite) of the recording")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--seed", type=int, default=0, help="the filter's seed for `slamdesk map` (without --map): the "
                    "spans change with it, so judge a change over several")
    ap.add_argument("--controls", default="", help="targets to import as control points (comma-separated); the "
                    "graph is re-optimised with them and only the others are measured")
    args = ap.parse_args()
    controls = {c for c in args.controls.split(",") if c}
    tmp = Path(tempfile.mkdtemp())
    rec_dir = args.recording or tmp / "sim"
    if args.recording is None:
        run("simulate", args.world, "--out", rec_dir, "--seed", 1)
    map_dir = args.map
    if map_dir is None:
        map_dir = tmp / "map"
        t0 = time.perf_counter()
        run("map", rec_dir, "--out", map_dir, "--seed", args.seed)
        print(f"slamdesk map: {time.perf_counter() - t0:.1f} s")
    report, rec, checks = span_report(rec_dir, map_dir, controls)
    out = args.out or Path("out") / f"survey-{rec.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.csv").write_text(report.pop("_csv"))
    (out / "report.html").write_text(report.pop("_html"))
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"{rec.name}: graph version {report['graph_version']}, {len(report['spans'])} spans between "
          f"{len(checks)} check points" + (f"; {len(controls)} control points" if controls else "")
          + (f"; check points vs surveyed: RMSE {100 * report['check_points']['rmse_m']:.1f} cm, max "
             f"{100 * report['check_points']['max_m']:.1f} cm" if report["check_points"]["count"] else ""))
    print(f"{'span':<10}{'reference':>11}{'measured':>11}{'error':>10}")
    for sp in sorted(report["spans"], key=lambda x: -abs(x["error_m"]))[:10]:
        print(f"{sp['name']:<10}{sp['reference_m']:>11.4f}{sp['distance_3d_m']:>11.4f}{100 * sp['error_m']:>+8.1f} cm")
    sm = report["summary"]
    print(f"(the 10 largest of {len(report['spans'])}) mean {100 * sm['mean_error_m']:+.2f} cm, RMSE "
          f"{100 * sm['rmse_m']:.2f} cm, max {100 * sm['max_abs_error_m']:.2f} cm; {sm['passed']} of "
          f"{sm['with_reference']} within 5 cm ({'meets' if sm['all_within_tolerance'] else 'misses'} the bar), "
          f"{sm['within_2cm']} within 2 cm; report in {out}")


def span_report(rec_dir: Path, map_dir: Path, controls: set[str] = frozenset()) -> tuple[dict, object, list[str]]:
    """The accuracy report of a `slamdesk map` output folder: the recording's ground-truth
    targets imported through the API, each located where the map puts it, every pair of check
    points a span. Returns the report (with its CSV and HTML under `_csv`, `_html`), the
    recording and the check points' names. The map's own database is left as it was."""
    tmp = Path(tempfile.mkdtemp())
    # work on a copy of the database: the benchmark's targets stay out of the map's own
    data = tmp / "data"
    data.mkdir()
    shutil.copy(map_dir / "project.sqlite", data / "project.sqlite")
    (data / "recordings").symlink_to((map_dir / "recordings").resolve(), target_is_directory=True)
    store = Store(data)
    rec = read_recording(rec_dir)
    gt = rec.ground_truth
    # as the dashboard reaches the API: on loopback, with the header that marks its requests
    with TestClient(create_app(store, worker=True), base_url="http://127.0.0.1",
                    headers={"X-Requested-With": "slamdesk"}) as c:
        with store.session() as s:
            rid = s.scalars(select(m.Recording.id)).one()
            _, t, poses = repo.latest_trajectory(s, rid)
        lines = (rec_dir / "ground_truth" / "targets.csv").read_text().splitlines()
        marked = [lines[0]] + [f"{ln},{'control' if ln.split(',')[0] in controls else 'check'}" for ln in lines[1:]]
        targets = c.post(f"/api/recordings/{rid}/targets/import", json={"csv": "\n".join(marked), "name": "targets.csv"})
        targets.raise_for_status()
        by_name = {tg.id: tg for tg in gt.targets}
        for row in targets.json():
            tg = by_name[row["name"]]
            xyz, _ = target_in_map([tg.x, tg.y, tg.z], rec.vertical, gt.timestamps, gt.poses, t, poses)
            c.patch(f"/api/targets/{row['id']}", json={"x": xyz[0], "y": xyz[1], "z": xyz[2]}).raise_for_status()
        if controls:
            job = c.post(f"/api/recordings/{rid}/optimise").json()
            t0 = time.perf_counter()
            url = f"/api/jobs/{job['id']}"
            while (status := c.get(url).json()["status"]) not in ("done", "failed", "cancelled"):
                time.sleep(1)
            print(f"re-optimised with control points {sorted(controls)}: {status} in {time.perf_counter() - t0:.1f} s")
        checks = sorted(n for n in by_name if n not in controls)
        for a, b in itertools.combinations(checks, 2):
            c.post(f"/api/recordings/{rid}/spans", json={"a": a, "b": b}).raise_for_status()
        report = c.get(f"/api/recordings/{rid}/report").json()
        report["_csv"] = c.get(f"/api/recordings/{rid}/report.csv").text
        report["_html"] = c.get(f"/api/recordings/{rid}/report.html").text
    store.close()
    shutil.rmtree(tmp, ignore_errors=True)
    return report, rec, checks


if __name__ == "__main__":
    main()
