"""The loop search, start to end: visual candidates (where there is a camera), LiDAR candidates,
each verified by scan matching (verify.py); the LiDAR ones checked against the images; the
automatically accepted ones checked against each other (consistency.py). The loops stage calls
this and stores what it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ..config import PipelineConfig
from ..recording.model import Recording
from ..slam.result import Node
from .consistency import inconsistent_loops
from .lidar import lidar_candidates
from .verify import LoopCandidate, LoopVerifier
from .visual import camera_vectors, image_agreement, visual_candidates
from .vocabulary import Vocabulary


@dataclass
class LoopSearch:
    candidates: list[LoopCandidate]  # visual first, then the LiDAR ones the camera did not find
    lidar: int  # LiDAR candidates found (before dropping pairs the camera found too)
    visual: int
    image_matches: int  # image pairs the vocabulary matched
    inconsistent: int = 0  # auto-accepted loops held because they disagree with the others

    @property
    def accepted(self) -> int:
        return sum(c.status == "accepted" for c in self.candidates)


def find_loops(rec: Recording, nodes: list[Node], weak_ranges: list[tuple[int, int]], cfg: PipelineConfig,
               progress: Callable[[float, str], None] | None = None) -> LoopSearch:
    """Loop candidates between `nodes` (the SLAM estimate's keyframes), `weak_ranges` the scan
    ranges of its weak stretches (a loop with both ends in them is never accepted by itself)."""
    report = progress or (lambda f, msg: None)
    report(0.01, "preparing the loop search")
    verifier = LoopVerifier(rec.horizontal, nodes, cfg.loops, cfg.slam.matching, cfg.map, weak_ranges)
    visual: list[LoopCandidate] = []
    image_matches: list = []
    vectors = None
    cam = rec.cameras[0] if rec.cameras and rec.cameras[0].image_paths else None
    if cam is not None and cfg.loops.visual:
        voc = Vocabulary.load(cfg.loops.vocabulary)
        vectors = camera_vectors(cam, voc, cfg.loops, lambda f, msg: report(0.3 * f, f"visual loops: {msg}"))
        visual, image_matches = visual_candidates(cam, vectors, rec.horizontal.timestamps, verifier, voc.num_words,
                                                  cfg.loops, lambda f, msg: report(0.3 + 0.2 * f, msg))
    lidar = []
    if cfg.loops.lidar:
        a = 0.5 if vectors is not None else 0.0
        lidar = lidar_candidates(verifier, cfg.loops, lambda f, msg: report(a + (0.95 - a) * f, msg))
    if vectors is not None and cam is not None:
        # where there are images, a LiDAR loop is accepted only if they agree too: repeated
        # geometry (a row of identical bays) matches scans at the wrong place
        for c in lidar:
            c.image_score = image_agreement(vectors, cam.timestamps, nodes[c.node_a].timestamp,
                                            nodes[c.node_b].timestamp)
            if c.status == "accepted" and c.image_score < cfg.loops.min_normalised_score:
                c.status = "pending"
                c.evidence["held_for_review"] = "the scans match, the camera images at the two nodes do not"
    # a pair of nodes found by both keeps the visual candidate (it has the images)
    pairs = {(c.node_a, c.node_b) for c in visual}
    cands = visual + [c for c in lidar if (c.node_a, c.node_b) not in pairs]
    accepted = [c for c in cands if c.status == "accepted"]
    held = inconsistent_loops(accepted, verifier.poses, verifier.travelled, cfg.loops.consistency_floor_m,
                              cfg.loops.accept_max_drift_per_m) if cfg.loops.consistency else {}
    for k, why in held.items():
        c = accepted[k]
        c.status = "pending"
        c.evidence["inconsistent"] = why
        c.evidence["held_for_review"] = f"inconsistent: {why}"
    return LoopSearch(cands, len(lidar), len(visual), len(image_matches), len(held))
