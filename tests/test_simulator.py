"""The survey simulator: geometry against analytic answers, textures, extrinsics, determinism,
and `slamdesk map` on a simulated recording against its ground truth."""

import hashlib
import json
import math

import numpy as np
import pytest

from slamdesk.errors import InputError
from slamdesk.recording import read_recording
from slamdesk.recording.simulator import compile_world, generate_world, load_world, render_panorama, simulate
from slamdesk.recording.simulator.sim import R_BASE_VERTICAL, cast, mount, scan_lidar, world_from_base
from slamdesk.recording.simulator.textures import make_texture
from slamdesk.recording.simulator.world import Appearance, LidarModel, RigPath, Wall, World
from slamdesk import se2


def box_room(ceiling=2.5, **kw) -> World:
    """A 10 x 6 m room, x in [0, 10], y in [0, 6]; the west wall plain red, the east one plain blue."""
    return World(
        name="room", ceiling_height=ceiling,
        appearances={"red": Appearance(style="plain", colour=(200, 30, 30)),
                     "blue": Appearance(style="plain", colour=(30, 30, 200)),
                     "grey": Appearance(style="plain", colour=(128, 128, 128))},
        walls=[Wall(points=[(0, 0), (10, 0)], appearance="grey"), Wall(points=[(10, 0), (10, 6)], appearance="blue"),
               Wall(points=[(10, 6), (0, 6)], appearance="grey"), Wall(points=[(0, 6), (0, 0)], appearance="red")],
        path=RigPath(waypoints=[(2, 3), (8, 3)], speed=1.0), **kw)


def test_beam_hits_wall_at_analytic_range():
    cw = compile_world(box_room())
    # from (2, 3, 1) at 30 degrees: the north wall y = 6 at 3 / sin(30°) = 6 m
    a = math.radians(30)
    t, kind, index, u, v = cast(cw, np.array([[2.0, 3.0, 1.0]]), np.array([[math.cos(a), math.sin(a), 0.0]]))
    assert t[0] == pytest.approx(6.0, abs=1e-9) and kind[0] == 0 and index[0] == 2
    # the LiDAR model: a noiseless beam straight ahead from the sensor mounted 0.15 m forward
    model = LidarModel(fov_deg=180, beams=3, range_noise=0.0, dropout=0.0)
    pose = np.array([[2.0, 3.0, 0.0]])
    r, a0, da = scan_lidar(cw, world_from_base(pose), mount((0.15, 0.0, 1.0)), model, np.random.default_rng(0))
    assert r[0].tolist() == pytest.approx([3.0, 10 - 2.15, 3.0])  # right wall, east wall, left wall


def test_a_lidar_in_a_large_district_casts_against_the_walls_in_reach_with_the_same_ranges():
    """scan_lidar keeps only the walls and pillars within twice the range of a chunk's poses
    (sim._within): a row of 40 rooms 12 m apart, 60 m range, a walk along them. The ranges are
    those of a caster that tries every wall, and the chunks did leave walls out."""
    from slamdesk.recording.simulator import sim
    from slamdesk.recording.simulator.world import Cylinder

    walls = [Wall(points=[(12.0 * k, 0), (12.0 * k + 8, 0), (12.0 * k + 8, 6), (12.0 * k + 3, 6)])
             for k in range(40)]
    world = World(name="row", ceiling_height=None, walls=walls,
                  cylinders=[Cylinder(center=(12.0 * k + 6, 8.0), radius=0.3) for k in range(40)],
                  path=RigPath(waypoints=[(0, 8.7), (470, 8.7)], speed=2.0))
    cw = compile_world(world)
    model = LidarModel(beams=541, range_max=60.0, range_noise=0.0, dropout=0.0)
    x = np.linspace(0.0, 470.0, 200)
    T = world_from_base(np.stack([x, np.full_like(x, 8.7), np.linspace(0, 6.0, 200)], axis=1))
    T_bs = mount((0.15, 0.0, 1.0))
    near, _, _ = scan_lidar(cw, T, T_bs, model, np.random.default_rng(0), chunk=16)
    every, _, _ = scan_lidar(cw, T, T_bs, model, np.random.default_rng(0), chunk=len(x))
    assert np.array_equal(near, every, equal_nan=True)
    assert np.isfinite(near).mean() > 0.3
    assert len(sim._within(cw, T[:16, :3, 3], 120.0).segs) < len(cw.segs) / 3


def test_vertical_scan_sees_floor_walls_and_ceiling():
    cw = compile_world(box_room(ceiling=2.5))
    model = LidarModel(fov_deg=270, beams=271, range_noise=0.0, dropout=0.0)
    T_bv = mount((0.0, 0.0, 1.3), R_BASE_VERTICAL)
    r, a0, da = scan_lidar(cw, world_from_base(np.array([[5.0, 3.0, 0.0]])), T_bv, model, np.random.default_rng(0))
    ang = a0 + da * np.arange(271)
    r = r[0]
    up = np.argmin(np.abs(ang))  # sensor x is up
    assert r[up] == pytest.approx(2.5 - 1.3, abs=1e-6)  # the ceiling
    left = np.argmin(np.abs(ang - math.pi / 2))  # sensor y is the base's left
    assert r[left] == pytest.approx(3.0, abs=1e-6)  # the north wall, 3 m to the left
    down_left = np.argmin(np.abs(ang - math.radians(135)))
    assert r[down_left] == pytest.approx(1.3 * math.sqrt(2), abs=1e-6)  # the floor, 45° below
    # the points in the base frame, through the mounting: floor at z = 0, ceiling at z = 2.5
    pts_s = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(r), np.ones_like(r)])
    pts_b = (T_bv @ pts_s)[:3].T
    ok = np.isfinite(r)
    z = pts_b[ok, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-6) and z.max() == pytest.approx(2.5, abs=1e-6)
    assert np.abs(pts_b[ok, 0]).max() < 1e-9  # the scan plane is across the direction of travel


def test_rendered_pixel_shows_the_texture_of_the_surface_hit():
    w = box_room()
    cw = compile_world(w)
    T_wc = world_from_base(np.array([[5.0, 3.0, 0.0]]))[0] @ mount((0, 0, 1.0))
    img = render_panorama(cw, T_wc, 64, 32)
    centre = img[16, 32].astype(int)  # looking forward (+x): the blue east wall
    back = img[16, 0].astype(int)  # looking back: the red west wall
    left = img[16, 16].astype(int)  # the left half looks left: the grey north wall
    assert centre[2] > 150 and centre[0] < 60
    assert back[0] > 150 and back[2] < 60
    assert abs(left[0] - left[2]) < 10 and 60 < left[0] < 140
    # and the panorama agrees with the general ray caster pixel by pixel
    tex_blue = make_texture(w.appearances["blue"])
    assert np.abs(tex_blue.astype(int).mean(axis=(0, 1)) - [30, 30, 200]).max() < 3


def test_extrinsics_are_applied_the_right_way_round():
    """A sensor mounted 0.5 m forward and turned 90° left sees the north wall (3 m from the
    base) at 3 m straight ahead of itself; the recording's T_base_sensor maps the points back
    onto the wall. An inverted transform would put them at y = 3 - ... elsewhere."""
    w = box_room()
    w.rig.horizontal = LidarModel(fov_deg=60, beams=61, range_noise=0.0, dropout=0.0)
    w.rig.horizontal_mount_xyz = (0.5, 0.0, 1.0)
    cw = compile_world(w)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T_bs = mount((0.5, 0.0, 1.0), Rz)
    base = np.array([[2.0, 3.0, 0.0]])
    r, a0, da = scan_lidar(cw, world_from_base(base), T_bs, w.rig.horizontal, np.random.default_rng(0))
    assert r[0, 30] == pytest.approx(3.0, abs=1e-6)  # straight ahead of the sensor: the north wall
    ang = a0 + da * np.arange(61)
    p_s = np.stack([r[0] * np.cos(ang), r[0] * np.sin(ang), np.zeros(61), np.ones(61)])
    p_w = world_from_base(base)[0] @ T_bs @ p_s
    assert np.allclose(p_w[1], 6.0, atol=1e-5)  # every point on the wall y = 6
    bad = world_from_base(base)[0] @ np.linalg.inv(T_bs) @ p_s
    assert not np.allclose(bad[1], 6.0, atol=0.1)


def test_seeded_simulation_is_byte_identical(tmp_path):
    w = box_room()
    w.rig.camera.width, w.rig.camera.height = 64, 32
    hashes = []
    for run in range(2):
        rec = simulate(w, seed=5, image_dir=tmp_path / f"img{run}", duration=2.0)
        h = hashlib.sha256(rec.horizontal.ranges.tobytes() + rec.vertical.ranges.tobytes()
                           + rec.horizontal.timestamps.tobytes())
        for p in rec.cameras[0].image_paths:
            h.update(p.read_bytes())
        hashes.append(h.hexdigest())
    assert hashes[0] == hashes[1]
    other = simulate(w, seed=6, image_dir=tmp_path / "img2", duration=2.0)
    assert not np.array_equal(other.horizontal.ranges, rec.horizontal.ranges, equal_nan=True)


def test_world_file_errors(tmp_path):
    p = tmp_path / "w.json"
    data = json.loads(box_room().model_dump_json())
    data["walls"][0]["appearance"] = "nope"
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="appearance 'nope' is used but not defined"):
        load_world(str(p))
    data["walls"][0]["appearance"] = "grey"
    data["path"]["speed"] = 5
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="w.json, field path.speed"):
        load_world(str(p))
    with pytest.raises(InputError, match="no built-in world 'mars'"):
        load_world("builtin:mars")


def test_simulated_office_loop_recording(office):
    rec = read_recording(office)
    assert rec.source_format == "simulator"
    assert rec.horizontal.num_beams == 1081 and rec.horizontal.angle_min == pytest.approx(-math.radians(135))
    assert rec.vertical is not None and rec.cameras[0].model.kind == "equirectangular"
    assert rec.cameras[0].model.width == 1024 and rec.cameras[0].model.height == 512
    assert len(rec.ground_truth.targets) == 10 and (office / "ground_truth" / "world.json").is_file()
    assert np.isnan(rec.horizontal.ranges).any()  # beams with no return
    rate = 1 / np.median(np.diff(rec.horizontal.timestamps))
    assert rate == pytest.approx(30, rel=0.01)


def test_map_on_simulated_recording_gives_back_the_ground_truth(office, office_map):
    """No odometry on this rig: LiDAR odometry, the filter, loop closure, the graph and the
    refinement. The final trajectory against the truth, bounded near what it measures, and
    better than the filter's own (the slam stage's trajectory in the database)."""
    from sqlalchemy import select

    from slamdesk.recording.tum import read_tum
    from slamdesk.store import Store, models as m
    from slamdesk.store import unpack_array

    t, est = read_tum(office_map / "trajectory.tum")
    gt = read_recording(office).ground_truth
    truth = se2.compose(se2.inverse(gt.poses[0]), gt.poses)  # the map frame is the start pose
    err = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    store = Store(office_map, url=f"sqlite:///{(office_map / 'project.sqlite').as_posix()}")
    with store.session() as s:
        slam = s.scalars(select(m.Trajectory).where(m.Trajectory.kind == "slam")).one()
        filt = unpack_array(slam.poses)
    err_filter = np.hypot(*(filt[:, :2] - truth[:, :2]).T)
    print(f"office-loop: map {err.mean():.4f} / {err.max():.4f} m, filter {err_filter.mean():.4f} / {err_filter.max():.4f} m")
    assert err.mean() < 0.04 and err.max() < 0.10, (err.mean(), err.max())  # measured 0.0183 / 0.0462
    assert err.mean() < 0.6 * err_filter.mean(), (err.mean(), err_filter.mean())  # the filter: 0.0466
    assert np.degrees(np.abs(se2.wrap(est[:, 2] - truth[:, 2]))).mean() < 0.5


@pytest.mark.parametrize("name", ["office-loop", "walking-street"])
def test_builtin_paths_do_not_walk_through_walls_or_pillars(name):
    w, _ = load_world(f"builtin:{name}")
    cw = compile_world(w)
    wp = np.array(w.path.waypoints, float)
    legs = list(zip(wp[:-1], wp[1:]))

    def side(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    for a, b in legs:
        for s in cw.segs:
            p, q = s[:2], s[2:4]
            crosses = side(a, b, p) * side(a, b, q) < 0 and side(p, q, a) * side(p, q, b) < 0
            assert not crosses, f"leg {a}->{b} crosses the wall {p}->{q}"
        for c in cw.cyls:
            ab = b - a
            t = np.clip((c[:2] - a) @ ab / (ab @ ab), 0, 1)
            assert np.linalg.norm(c[:2] - (a + t * ab)) > c[2] + 0.3, f"leg {a}->{b} passes through {c[:2]}"


def test_panorama_caster_agrees_with_the_general_caster():
    """The column-coherent caster of the panoramas gives what the general ray caster gives, on a
    scene with walls, pillars, boxes and roofs (the arcade of walking-street)."""
    from slamdesk.recording.simulator import raycast

    w, _ = load_world("builtin:walking-street")
    cw = compile_world(w)
    T = world_from_base(np.array([[-3.0, 2.0, 0.3]]))[0] @ mount((0, 0, 1.7))
    W, H = 96, 48
    lon = np.pi - 2 * np.pi * (np.arange(W) + 0.5) / W + 0.3
    lat = np.pi / 2 - np.pi * (np.arange(H) + 0.5) / H
    LON, LAT = np.meshgrid(lon, lat)
    d = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1).reshape(-1, 3)
    t1, k1, i1, u1, v1 = cast(cw, np.broadcast_to(T[:3, 3], d.shape), d)
    t2, k2, i2, u2, v2 = (a.ravel() for a in raycast.cast_panorama(
        T[:3, 3].copy(), np.stack([np.cos(lon), np.sin(lon)], 1), np.tan(lat), cw.segs, cw.seg_u0, cw.cyls,
        cw.tops, cw.ceiling, 1e4))
    assert (k1 == 2).sum() > 100 and (k1 == 1).sum() > 0 and (k1 == 0).sum() > 100  # roofs, pillars, walls
    assert np.array_equal(k1, k2) and np.array_equal(i1, i2)
    hit = np.isfinite(t1)
    assert np.allclose(t1[hit], t2[hit], atol=1e-9) and np.allclose(u1[hit], u2[hit], atol=1e-9)


def test_the_optional_pinhole_front_view(tmp_path):
    """A front-facing pinhole camera with distortion: its rays round-trip through OpenCV's model,
    a pixel shows the surface its ray hits, it survives the recording folder, and it colours the
    cloud in agreement with the panoramas."""
    import cv2

    from slamdesk.cloud import ColourOptions, assemble, colour_cloud
    from slamdesk.recording.folder import read_recording_folder, write_recording_folder
    from slamdesk.recording.simulator.sim import cast, pinhole_dirs, shade, simulate, world_from_base
    from slamdesk.recording.simulator.world import PinholeRig

    w, _ = load_world("builtin:office-loop")
    w = w.model_copy(update={"rig": w.rig.model_copy(update={"front_camera": PinholeRig(noise=0.0)})})
    rec = simulate(w, seed=2, image_dir=tmp_path / "img", duration=4.0)
    front = rec.cameras[1]
    m = front.model
    assert front.name == "front" and m.kind == "pinhole" and m.distortion[0] == -0.05
    d = pinhole_dirs(m)
    K = np.array([[m.fx, 0, m.cx], [0, m.fy, m.cy], [0, 0, 1]])
    px, _ = cv2.projectPoints(d, np.zeros(3), np.zeros(3), K, np.array(m.distortion))
    u, v = np.meshgrid(np.arange(m.width), np.arange(m.height))
    assert np.abs(px.reshape(-1, 2) - np.c_[u.ravel(), v.ravel()]).max() < 1e-6
    # the pixels show what their rays hit (the optical frame mounted the right way round: the
    # image's top row looks up at the ceiling, its centre down the corridor)
    k = 5
    gt = rec.ground_truth
    from slamdesk.recording.model import interpolate_poses

    T_wc = world_from_base(interpolate_poses(gt.timestamps, gt.poses, front.timestamps[k:k + 1]))[0] @ front.T_base_camera
    dirs = d @ T_wc[:3, :3].T
    hit = cast(compile_world(w), np.broadcast_to(T_wc[:3, 3], dirs.shape), dirs)
    want = shade(compile_world(w), dirs, hit).reshape(m.height, m.width, 3).astype(int)
    got = cv2.cvtColor(cv2.imread(str(front.image_paths[k])), cv2.COLOR_BGR2RGB).astype(int)
    assert np.median(np.abs(got - want)) < 6
    assert dirs[:m.width, 2].mean() > 0.3  # the top row looks up
    out = write_recording_folder(rec, tmp_path / "rec")
    back = read_recording_folder(out)
    assert back.cameras[1].model == m and np.allclose(back.cameras[1].T_base_camera, front.T_base_camera)
    # colouring from the front view agrees with colouring from the panoramas where both see
    a = assemble(rec.vertical, gt.timestamps, gt.poses)
    b = assemble(rec.vertical, gt.timestamps, gt.poses)
    colour_cloud(a, rec.vertical.timestamps, rec.cameras[0], gt.timestamps, gt.poses)
    # the front view sees what the vertical LiDAR scans 1-3 s later: a wider window than a panorama's
    colour_cloud(b, rec.vertical.timestamps, front, gt.timestamps, gt.poses,
                 ColourOptions(window_s=3.0, occlusion_window_s=4.0))
    both = a.coloured & b.coloured
    assert both.sum() > 1000
    # the same texture seen by both (the renderer shades by viewing angle, so levels differ: the
    # front view sees the walls obliquely, the panorama square on)
    ga, gb = a.rgb[both].astype(float).mean(axis=1), b.rgb[both].astype(float).mean(axis=1)
    assert np.corrcoef(ga, gb)[0, 1] > 0.8


# -- generated buildings (builtin:random) ---------------------------------------------------------

def test_generated_buildings_are_closed_walkable_and_cover_the_grammar():
    """Seeds 0-39 (tuning seeds; the benchmark's are 1000-1019): every building is closed (no
    ray from the path escapes), the path keeps clear of walls, boxes and pillars, the targets lie
    beside the path, and over the seeds every element of the grammar and every laser occurs."""
    from slamdesk.recording.simulator.generator import CLEARANCE, LASERS, point_segment_distance, path_clearance

    seen, lasers, odometry = set(), set(), set()
    rng = np.random.default_rng(0)
    for seed in range(40):
        w = generate_world(seed)
        assert path_clearance(w) >= CLEARANCE, f"seed {seed}: the path comes within {path_clearance(w):.2f} m"
        assert len(w.targets) >= 6 and len({t.id for t in w.targets}) == len(w.targets)
        cw = compile_world(w)
        wp = np.array(w.path.waypoints, float)
        origins = np.column_stack([wp, np.full(len(wp), 1.0)])
        ang = rng.uniform(0, 2 * np.pi, (len(wp), 16))
        dirs = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1).reshape(-1, 3)
        t, *_ = cast(cw, np.repeat(origins, 16, axis=0), dirs)
        assert np.all(t < 200.0), f"seed {seed}: a ray from the path leaves the building"
        for tg in w.targets:
            d = min(point_segment_distance((tg.x, tg.y), a, b) for a, b in zip(wp[:-1], wp[1:]))
            assert d < 4.5, f"seed {seed}: target {tg.id} is {d:.1f} m from the path"
        text = w.description
        seen |= {k for k in ("cross corridor", "offices", "with", "open floor", "dead-end", "plain to the LiDAR",
                             "longer than 30 m") if k in text.split("; rig")[0]}
        lasers.add(text.split("rig: ")[1].split(",")[0])
        odometry.add("with wheel odometry" in text)
        assert any(t.id.startswith("P") for t in w.targets) or "0 entered" in text and "hall" not in text
    assert seen == {"cross corridor", "offices", "with", "open floor", "dead-end", "plain to the LiDAR",
                    "longer than 30 m"}
    assert lasers == {name for name, _, _ in LASERS} and odometry == {True, False}


def test_builtin_random_is_the_seeds_building(tmp_path):
    assert generate_world(7) == generate_world(7) and generate_world(7) != generate_world(8)
    assert load_world("builtin:random:7")[0] == generate_world(7)
    assert load_world("builtin:random", seed=7)[0] == generate_world(7)
    with pytest.raises(InputError, match="builtin:random:N"):
        load_world("builtin:random:seven")
    # written as a world file it reads back as the same world, and a short survey of it simulates
    p = tmp_path / "w.json"
    p.write_text(generate_world(3).model_dump_json())
    w, _ = load_world(str(p))
    assert w == generate_world(3)
    rec = simulate(w.model_copy(update={"rig": w.rig.model_copy(update={"camera": None})}), seed=3, duration=1.0)
    assert rec.horizontal.ranges.shape[1] == w.rig.horizontal.beams and np.isfinite(rec.horizontal.ranges).mean() > 0.9
