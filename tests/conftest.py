from __future__ import annotations

import bz2
import math
from pathlib import Path

import pytest

from datapaths import INTEL


@pytest.fixture(scope="session")
def intel_lines() -> list[str]:
    with bz2.open(INTEL, "rt") as f:
        return f.readlines()


@pytest.fixture
def intel_head(tmp_path, intel_lines) -> Path:
    """The first ~1,000 lines of the Intel log (about 330 scans with odometry), as a plain file."""
    p = tmp_path / "intel-head.clf"
    p.write_text("".join(intel_lines[:1000]))
    return p


@pytest.fixture
def three_nodes(tmp_path):
    """A store with one recording of three nodes along x (one every metre, the last turned 90
    degrees), two sub-maps and one pending loop candidate: what the edit service and the undo
    work on."""
    from slamdesk.store import Store
    from slamdesk.store import models as m

    store = Store(tmp_path / "data")
    with store.session() as s:
        p = m.Project(name="site")
        s.add(p)
        s.flush()
        r = m.Recording(project_id=p.id, name="walk", source_path="-", source_format="simulator", folder="-")
        s.add(r)
        s.flush()
        for i, (x, th, sm) in enumerate([(0.0, 0.0, 0), (1.0, 0.0, 0), (2.0, math.pi / 2, 1)]):
            s.add(m.Node(recording_id=r.id, index=i, scan_index=10 * i, timestamp=float(i), x=x, y=0.0, theta=th,
                         submap_index=sm))
        s.add(m.LoopCandidate(recording_id=r.id, node_a=0, node_b=2, dx=2.0, dy=0.0, dtheta=0.0,
                              information=[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], method="lidar"))
    return store


@pytest.fixture(scope="module")
def s3():
    """An S3-compatible server on loopback (tests/s3server.py: SeaweedFS where built, else moto)."""
    from s3server import s3_server

    with s3_server() as server:
        print(f"S3 server: {server.kind}")
        yield server
