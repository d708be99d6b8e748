"""Visual loop candidates (the seed paper, section III-C, with DBoW2's safeguards).

1. Every panorama below latitude +45 degrees (the walls and the floor; the ceiling is left out)
   is described by ORB and turned into a BoW vector (vocabulary.py).
2. Each image queries the database of the images taken more than `time_window_s` before it
   (the paper's eq. 11); the score is normalised by the score against the image just before it
   in time, as DBoW2 does, so that a feature-poor place cannot win by low scores all round.
3. Matches above `min_normalised_score` are grouped into islands of neighbouring images; the best
   island must agree with those of the last `temporal_consistency` queries.
4. For an image match at (t1, t2): the LiDAR nodes within `lidar_window_scans` scans of t1 and of
   t2 (the windows L^s; s = 11 for a 30 Hz LiDAR and a 5 Hz camera), and of those the pair at
   minimum distance in the current estimate (eq. 12), verified by scan matching and ICP."""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Iterator

import cv2
import numpy as np

from ..config import LoopConfig
from ..recording.model import Camera
from .verify import LoopCandidate, LoopVerifier
from .vocabulary import ImageDatabase, Vocabulary, l1_score, orb_features

Progress = Callable[[float, str], None]
# images described ahead of the one consumed (iter_descriptors): enough to keep every core busy
AHEAD = 32


def image_band(image: np.ndarray, kind: str) -> np.ndarray:
    """The part of an image that is described: a panorama below latitude +45 degrees (the
    ceiling, the same everywhere, is left out)."""
    if kind == "equirectangular":
        return image[image.shape[0] // 4:]
    return image


def iter_descriptors(camera: Camera, cfg: LoopConfig, progress: Progress | None = None) -> Iterator[np.ndarray]:
    """Every image's ORB descriptors, in order, each as soon as it and those before it are done.
    Decoding and ORB release the GIL: one thread a core, at most AHEAD images ahead of the
    consumer, so that what is held does not grow with the survey (an hour's descriptors are
    290 MB)."""
    n = len(camera.image_paths)

    def describe(p) -> np.ndarray:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        return np.zeros((0, 32), np.uint8) if img is None else orb_features(image_band(img, camera.model.kind),
                                                                            cfg.orb_features)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        pending: deque[Future] = deque()
        paths = iter(camera.image_paths)
        for k in range(n):
            while len(pending) < AHEAD and (p := next(paths, None)) is not None:
                pending.append(pool.submit(describe, p))
            if progress and k % 20 == 0:
                progress(k / max(n, 1), f"ORB features: image {k}/{n}")
            yield pending.popleft().result()


def describe_camera(camera: Camera, cfg: LoopConfig, progress: Progress | None = None) -> list[np.ndarray]:
    """Every image's ORB descriptors, in order (iter_descriptors, held)."""
    return list(iter_descriptors(camera, cfg, progress))


@dataclass
class ImageMatch:
    query: int  # the later image
    match: int  # the earlier image
    score: float  # L1 score
    normalised: float  # score / score against the previous image


def image_matches(vectors: list, timestamps: np.ndarray, num_words: int, cfg: LoopConfig) -> list[ImageMatch]:
    """Loop matches between images, in time order: query, normalise, islands, temporal consistency."""
    db = ImageDatabase(num_words)
    out: list[ImageMatch] = []
    history: list[tuple[int, int] | None] = []  # the best island of each recent query
    last_emitted = -10 ** 9
    for i, v in enumerate(vectors):
        # images older than the window: those before the first within time_window_s of t_i
        older = int(np.searchsorted(timestamps, timestamps[i] - cfg.time_window_s, side="right"))
        island = None
        if older > 0 and i > 0 and v[0].size:
            scores = db.query(v)
            prev = scores[i - 1]
            scores[older:] = 0.0
            if prev > 0.01:
                norm = scores / prev
                good = np.flatnonzero(norm >= cfg.min_normalised_score)
                if good.size:
                    # islands: runs of matched images at most island_gap apart; the best by summed score
                    runs = np.split(good, np.flatnonzero(np.diff(good) > cfg.island_gap) + 1)
                    best = max(runs, key=lambda r: norm[r].sum())
                    island = (int(best[0]), int(best[-1]))
                    j = int(best[np.argmax(norm[best])])
                    if _consistent(history, island, cfg) and i - last_emitted >= cfg.min_gap_images:
                        out.append(ImageMatch(i, j, float(scores[j]), float(norm[j])))
                        last_emitted = i
        history.append(island)
        db.add(v)
    return out


def _consistent(history: list, island: tuple[int, int], cfg: LoopConfig) -> bool:
    """The last `temporal_consistency` queries found islands overlapping (within island_gap) the
    one before each, ending at this one."""
    need = cfg.temporal_consistency
    if need <= 0:
        return True
    cur = island
    for prev in reversed(history[-need:]):
        if prev is None or prev[0] > cur[1] + cfg.island_gap or cur[0] > prev[1] + cfg.island_gap:
            return False
        cur = prev
    return len(history) >= need


def node_window(node_scans: np.ndarray, scan_times: np.ndarray, t: float, s: int) -> np.ndarray:
    """The nodes among the s scans nearest in time to t (the window L^s); the nearest node if none."""
    k = int(np.clip(np.searchsorted(scan_times, t), 0, len(scan_times) - 1))
    lo, hi = k - s // 2, k + s // 2
    sel = np.flatnonzero((node_scans >= lo) & (node_scans <= hi))
    if sel.size == 0:
        sel = np.array([int(np.argmin(np.abs(scan_times[node_scans] - t)))])
    return sel


def min_distance_pair(poses: np.ndarray, wa: np.ndarray, wb: np.ndarray) -> tuple[int, int]:
    """Eq. 12: the pair (a in wa, b in wb) of nodes nearest to each other in the current estimate."""
    d = np.hypot(poses[wa, 0][:, None] - poses[wb, 0][None], poses[wa, 1][:, None] - poses[wb, 1][None])
    i, j = np.unravel_index(np.argmin(d), d.shape)
    return int(wa[i]), int(wb[j])


def camera_vectors(camera: Camera, voc: Vocabulary, cfg: LoopConfig, progress: Progress | None = None) -> list:
    """The BoW vector of every image of the camera; each image's descriptors are let go once its
    vector is made."""
    return [voc.bow(d) for d in iter_descriptors(camera, cfg, progress)]


def image_agreement(vectors: list, times: np.ndarray, t_a: float, t_b: float, spread: int = 3) -> float:
    """How well the images at two times agree: the best L1 score of b's image against a's and its
    `spread` neighbours, normalised by the score of b's image against the one before it (as the
    visual search normalises)."""
    ia = int(np.argmin(np.abs(times - t_a)))
    ib = int(np.argmin(np.abs(times - t_b)))
    prev = l1_score(vectors[ib], vectors[ib - 1]) if ib > 0 else 1.0
    best = max(l1_score(vectors[j], vectors[ib]) for j in range(max(0, ia - spread), min(len(vectors), ia + spread + 1)))
    return best / prev if prev > 0.01 else 0.0


def visual_candidates(camera: Camera, vectors: list, scan_times: np.ndarray, verifier: LoopVerifier,
                      num_words: int, cfg: LoopConfig,
                      progress: Progress | None = None) -> tuple[list[LoopCandidate], list[ImageMatch]]:
    report = progress or (lambda f, m: None)
    matches = image_matches(vectors, camera.timestamps, num_words, cfg)
    node_scans = np.array([n.scan_index for n in verifier.nodes])
    out = []
    seen = set()
    for k, mt in enumerate(matches):
        wa = node_window(node_scans, scan_times, camera.timestamps[mt.match], cfg.lidar_window_scans)
        wb = node_window(node_scans, scan_times, camera.timestamps[mt.query], cfg.lidar_window_scans)
        a, b = min_distance_pair(verifier.poses, wa, wb)
        if a >= b or (a, b) in seen:
            continue
        seen.add((a, b))
        g = verifier.travelled[b] - verifier.travelled[a]
        window_deg = min(cfg.window_deg + cfg.drift_deg_per_m * g, cfg.max_window_deg)
        # the images say b stands where a stood, however far the estimate has drifted: search
        # there (with b's heading), as wide as two viewpoints of one image match can be apart
        at_a = np.array([verifier.poses[a, 0], verifier.poses[a, 1], verifier.poses[b, 2]])
        cand = verifier.verify(a, b, cfg.visual_window_m, window_deg, "visual", image_score=mt.normalised,
                               initial=at_a)
        if cand is None:  # the images agree, the scans do not: the reviewer decides
            cand = verifier.unverified(a, b, "visual", mt.normalised)
        cand.evidence.update({"image_a": int(mt.match), "image_b": int(mt.query), "image_l1": mt.score})
        out.append(cand)
        report((k + 1) / len(matches), f"verified {k + 1}/{len(matches)} image matches")
    return out, matches
