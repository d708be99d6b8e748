"""The vocabulary of binary words, the image database, and visual loop matching: on the real
images in ../shared/data/images and on the simulated office loop's panoramas."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from datapaths import DATA
from slamdesk.config import PipelineConfig
from slamdesk.errors import InputError
from slamdesk.loops.visual import describe_camera, image_matches, min_distance_pair, node_window
from slamdesk.loops.vocabulary import DEFAULT_VOCABULARY, ImageDatabase, Vocabulary, l1_score, orb_features
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses

IMAGES = DATA / "images"


@pytest.fixture(scope="module")
def voc():
    return Vocabulary.load()


def _bow(voc, path):
    return voc.bow(orb_features(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)))


def test_default_vocabulary_ships(voc):
    assert DEFAULT_VOCABULARY.is_file()
    assert voc.k == 10 and voc.levels == 4 and voc.num_words > 5000
    ids, w = _bow(voc, IMAGES / "dbow2_demo" / "image0.png")
    assert ids.size > 100 and w.sum() == pytest.approx(1.0) and (w > 0).all()


def test_same_place_scores_above_different_places(voc):
    d = [_bow(voc, IMAGES / "dbow2_demo" / f"image{i}.png") for i in range(4)]
    # image1 and image3: the same staircase from nearby viewpoints; image0 is outdoors
    assert l1_score(d[1], d[3]) > max(l1_score(d[1], d[0]), l1_score(d[1], d[2]), l1_score(d[3], d[0]))
    s = [_bow(voc, IMAGES / "slambook2_loop" / f"{i}.png") for i in range(1, 11)]
    # 1.png and 10.png: almost the same pose
    assert l1_score(s[0], s[9]) > max(l1_score(s[0], x) for x in s[1:9])
    assert l1_score(s[0], s[0]) == pytest.approx(1.0)


def test_inverted_index_gives_the_l1_score(voc):
    vecs = [_bow(voc, p) for p in sorted((IMAGES / "slambook2_loop").glob("*.png"))]
    db = ImageDatabase(voc.num_words)
    for v in vecs:
        db.add(v)
    for q in vecs[:3]:
        assert np.allclose(db.query(q), [l1_score(q, v) for v in vecs])
    assert np.all(db.query(vecs[0], max_image=4)[4:] == 0)


def test_training_saving_and_loading(tmp_path):
    descs = [orb_features(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)) for p in sorted((IMAGES / "dbow2_demo").glob("*.png"))]
    a = Vocabulary.train(descs, k=4, levels=3, seed=1)
    assert 10 < a.num_words <= 4 ** 3
    a.save(tmp_path / "v.npz")
    b = Vocabulary.load(tmp_path / "v.npz")
    assert np.array_equal(a.words(descs[0]), b.words(descs[0])) and np.allclose(a.idf, b.idf)
    # a word's own centre falls in that word
    leaf = int(np.flatnonzero(a.word_of_node >= 0)[3])
    assert a.words(a.centres[leaf][None])[0] == a.word_of_node[leaf]
    (tmp_path / "bad.npz").write_bytes(b"not a vocabulary")
    with pytest.raises(InputError, match="bad.npz: is not a slamdesk vocabulary"):
        Vocabulary.load(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="does not exist"):
        Vocabulary.load(tmp_path / "none.npz")


def test_lidar_window_and_minimum_distance_pair():
    """Scans at 30 Hz, an image at t: the nodes among the 11 scans around it; then eq. 12."""
    scan_times = np.arange(300) / 30.0
    node_scans = np.array([0, 4, 9, 14, 15, 16, 22, 100, 104, 108, 250])
    w = node_window(node_scans, scan_times, 15 / 30.0, 11)  # scans 10..20
    assert node_scans[w].tolist() == [14, 15, 16]
    w = node_window(node_scans, scan_times, 200 / 30.0, 11)  # no node near: the nearest in time
    assert node_scans[w].tolist() == [250]
    poses = np.zeros((len(node_scans), 3))
    poses[:, 0] = [0, 1, 2, 3, 4, 5, 6, 5.2, 3.1, 1.0, 9]
    a, b = min_distance_pair(poses, np.array([3, 4, 5]), np.array([7, 8, 9]))
    assert (a, b) == (3, 8)  # 3.0 and 3.1 m


def test_visual_matches_on_the_office_loop(office, voc):
    """Image matches against the ground truth. The office loop repeats its wall posters in two
    corridors about 23 m apart, so some matches are wrong by design (for the review, and for
    the LiDAR verification to refuse); most are right, and most revisits are found."""
    rec = read_recording(office)
    cam = rec.cameras[0]
    cfg = PipelineConfig().loops.model_copy(update={"min_gap_images": 1})
    vecs = [voc.bow(d) for d in describe_camera(cam, cfg)]
    matches = image_matches(vecs, cam.timestamps, voc.num_words, cfg)
    gt = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, cam.timestamps)
    right = [m for m in matches if np.hypot(*(gt[m.query, :2] - gt[m.match, :2])) < 2.0]
    assert all(cam.timestamps[m.query] - cam.timestamps[m.match] > cfg.time_window_s for m in matches)
    # the queries that have a true revisit (an image older than the window within 2 m)
    revisits = 0
    for i in range(len(gt)):
        older = cam.timestamps < cam.timestamps[i] - cfg.time_window_s
        revisits += bool(older.any() and np.hypot(*(gt[older, :2] - gt[i, :2]).T).min() < 2.0)
    assert revisits > 20
    assert len(right) >= 0.95 * len(matches), (len(right), len(matches))
    assert len(right) >= 0.3 * revisits, (len(right), revisits)
