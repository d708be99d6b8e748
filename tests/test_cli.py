import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from datapaths import INTEL, INTEL_RELATIONS, ROOT

COMMANDS = [[], ["import"], ["jobs"], ["cancel"], ["serve"], ["worker"], ["demo"], ["map"], ["eval"], ["eval", "relations"]]


def slamdesk(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "slamdesk.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT)


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: " ".join(c) or "slamdesk")
def test_every_command_has_help(cmd):
    r = slamdesk(*cmd, "--help")
    assert r.returncode == 0 and "usage: slamdesk" in r.stdout


@pytest.fixture(scope="module")
def intel_out(tmp_path_factory):
    """`slamdesk map` on the whole Intel log with the odometry pass-through: a check of the
    reader, the exports and the metric together (the filter's own numbers are in bench/)."""
    out = tmp_path_factory.mktemp("intel")
    cfg = out / "passthrough.toml"
    cfg.write_text('[slam]\nmethod = "odometry-passthrough"\n')
    r = slamdesk("map", INTEL, "--out", out, "--config", cfg)
    assert r.returncode == 0, r.stderr
    return out


def test_map_on_intel_writes_every_product(intel_out):
    for name in ("trajectory.tum", "map.pgm", "map.yaml", "graph.g2o", "report.json", "project.sqlite"):
        assert (intel_out / name).is_file(), name
    lines = (intel_out / "trajectory.tum").read_text().splitlines()
    assert len(lines) == 13631
    # input timestamps unchanged, to the digit (the log's FLASER ipc_timestamp field)
    import bz2

    with bz2.open(INTEL, "rt") as f:
        stamps = [ln.split()[-3] for ln in f if ln.startswith("FLASER")]
    assert [ln.split()[0] for ln in lines] == stamps
    report = json.loads((intel_out / "report.json").read_text())
    assert report["stages"]["slam"]["method"] == "odometry-passthrough"
    assert "loops" not in report["stages"] and "optimise" not in report["stages"]  # nothing moves the odometry
    assert set(report["seconds"]) >= {"import", "slam", "export", "total"}
    assert report["config"]["map"]["resolution"] == 0.05
    assert report["recording"]["horizontal_scans"] == 13631


def test_map_files_read_back_with_other_readers(intel_out):
    from ruamel.yaml import YAML

    meta = YAML(typ="safe").load((intel_out / "map.yaml").read_text())
    img = cv2.imread(str(intel_out / meta["image"]), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and img.ndim == 2 and meta["resolution"] == 0.05
    assert {0, 205, 254} & set(np.unique(img).tolist()) and (img < 100).sum() > 1000  # walls
    # The start pose (map origin) is a free cell: find its pixel from origin + resolution.
    ox, oy = meta["origin"][:2]
    col, row = int(-ox / 0.05), img.shape[0] - 1 - int(-oy / 0.05)
    assert img[row, col] > 200
    vertices = [ln for ln in (intel_out / "graph.g2o").read_text().splitlines() if ln.startswith("VERTEX_SE2")]
    edges = [ln for ln in (intel_out / "graph.g2o").read_text().splitlines() if ln.startswith("EDGE_SE2")]
    assert len(edges) == len(vertices) - 1 and len(edges[0].split()) == 12


def test_eval_relations_on_odometry_gives_the_published_7_37_m(intel_out):
    r = slamdesk("eval", "relations", intel_out / "trajectory.tum", INTEL_RELATIONS, "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["relations_evaluated"] == 2984 and res["relations_missing"] == 0
    assert res["translational_error_m"]["mean"] == pytest.approx(7.37, abs=0.005)


def test_errors_are_one_line_and_non_zero(tmp_path):
    bad = tmp_path / "bad.clf"
    bad.write_text("FLASER 3 1.0 2.0\n")
    r = slamdesk("map", bad, "--out", tmp_path / "o")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "bad.clf, line 1" in r.stderr and "Traceback" not in r.stderr
    r = slamdesk("eval", "relations", tmp_path / "missing.tum", INTEL_RELATIONS)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    cfg = tmp_path / "cfg.json"
    cfg.write_text('{"map": {"resolution": -1}}')
    r = slamdesk("map", INTEL, "--out", tmp_path / "o2", "--config", cfg)
    assert r.returncode == 2 and "field map.resolution" in r.stderr
    # a worker's machine file: a wrong value or a stray table is named, and no worker starts
    wcfg = tmp_path / "worker.toml"
    for text, said in (('[worker]\nstale_s = -3\n', "field worker.stale_s"),
                       ('[worker]\nname = "a"\n[slam]\nparticles = 3\n', "one [worker] table"),
                       ('[worker]\nobjects = "s3://b"\npassword = "x"\n', "field worker.password")):
        wcfg.write_text(text)
        r = slamdesk("worker", "--cluster", "--config", wcfg)
        assert r.returncode == 2 and said in r.stderr and "worker.toml" in r.stderr, r.stderr


def test_import_and_jobs(tmp_path, intel_head):
    data = tmp_path / "data"
    r = slamdesk("import", intel_head, "--data", data)
    assert r.returncode == 0, r.stderr
    assert "as recording 1" in r.stdout
    r = slamdesk("jobs", "--data", data, "--json")
    jobs = json.loads(r.stdout)
    assert jobs[0]["status"] == "done" and jobs[0]["finished_stages"] == ["import", "slam", "loops", "optimise", "cloud"]
    bad = tmp_path / "bad.clf"
    bad.write_text("FLASER 3 1.0 2.0\n")
    r = slamdesk("import", bad, "--data", data, "--queue")
    assert r.returncode == 0 and "queued job 2" in r.stdout
    r = slamdesk("worker", "--data", data, "--once")
    assert "ran 1 job" in r.stdout
    jobs = json.loads(slamdesk("jobs", "--data", data, "--json").stdout)
    assert jobs[1]["status"] == "failed" and "bad.clf, line 1" in jobs[1]["error"]
