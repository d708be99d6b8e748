"""The 3D coloured cloud against the simulated world's truth.

    .venv/bin/python bench/cloud_benchmark.py [--recording DIR] [--trajectory TUM] [--world builtin:office-loop]

Without --recording it simulates the world (seed 1). The cloud is assembled from the vertical
LiDAR along --trajectory (a `slamdesk map` trajectory.tum, in the map frame = the start pose) or,
without it, along the true trajectory, and coloured from the panoramas. Prints: throughput
(assembly + colouring, image decoding included), the distance of the points from the true
surfaces (the issue's bar: 95% within 5 cm), and the colour error against what the colouring
image truly shows at the true surface point (noise-free render), with how often the image that
coloured a point truly sees it."""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slamdesk.cloud import assemble, colour_cloud
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk.recording.simulator.sim import _brightness, cast, compile_world, world_from_base
from slamdesk.recording.simulator.truth import seen_colour, surface_distance
from slamdesk.recording.simulator.world import World
from slamdesk.recording.tum import read_tum
from slamdesk import se2


def calibration_numbers(seeds: int) -> None:
    from slamdesk.cloud.calibration import calibrate, transform_error
    from slamdesk.recording.simulator.calibration import simulate_captures

    errs = []
    for seed in range(seeds):
        c = simulate_captures(seed=seed)
        t0 = time.perf_counter()
        res, _ = calibrate(c)
        dt, dr = transform_error(res.T_base_camera, c.true_T_base_camera)
        errs.append((dt, dr))
        print(f"calibration seed {seed}: {len(res.boards_used)}/{len(c.images)} boards, {1000 * dt:.1f} mm, "
              f"{dr:.3f} deg (1-sigma {res.sigma_rotation_deg:.3f} deg; nominal was off by "
              f"{1000 * transform_error(c.T_base_camera, c.true_T_base_camera)[0]:.0f} mm, "
              f"{transform_error(c.T_base_camera, c.true_T_base_camera)[1]:.2f} deg), {time.perf_counter() - t0:.1f} s")
    e = np.array(errs)
    print(f"calibration over {seeds} seeds: worst {1000 * e[:, 0].max():.1f} mm, {e[:, 1].max():.3f} deg "
          f"(the bar: 10 mm, 0.2 deg)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recording", type=Path)
    ap.add_argument("--world", default="builtin:office-loop")
    ap.add_argument("--trajectory", type=Path, help="a slamdesk trajectory.tum; default: the true trajectory")
    ap.add_argument("--calibration-seeds", type=int, default=5, help="simulated calibrations to run (0: none)")
    args = ap.parse_args()
    if args.calibration_seeds:
        calibration_numbers(args.calibration_seeds)
    rec_dir = args.recording
    if rec_dir is None:
        rec_dir = Path(tempfile.mkdtemp()) / "sim"
        subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", args.world, "--out", str(rec_dir),
                        "--seed", "1"], check=True, stdout=subprocess.DEVNULL)
    rec = read_recording(rec_dir)
    gt = rec.ground_truth
    world = World.model_validate_json((rec_dir / "ground_truth" / "world.json").read_text())
    cw = compile_world(world)
    if args.trajectory:
        traj_t, est = read_tum(args.trajectory)
        traj = se2.compose(np.broadcast_to(gt.poses[0], est.shape), est)  # map frame -> world frame
        source = str(args.trajectory)
    else:
        traj_t, traj, source = gt.timestamps, gt.poses, "the true trajectory"
    print(f"{platform.node()}, {platform.processor() or platform.machine()}; {rec.name}; poses from {source}")
    warm = assemble(rec.vertical, traj_t[:50], traj[:50])  # compile the kernels outside the timing
    colour_cloud(warm, rec.vertical.timestamps, rec.cameras[0], traj_t[:50], traj[:50])
    t0 = time.perf_counter()
    cloud = assemble(rec.vertical, traj_t, traj)
    t1 = time.perf_counter()
    stats = colour_cloud(cloud, rec.vertical.timestamps, rec.cameras[0], traj_t, traj)
    t2 = time.perf_counter()
    n = len(cloud)
    print(f"{n:,} points from {rec.vertical.num_scans} vertical scans; assembly {t1 - t0:.2f} s, colouring "
          f"{t2 - t1:.2f} s ({stats['images']} panoramas, decoding included): "
          f"{n / (t2 - t0) / 1e6:.2f} M points/s")
    from slamdesk.cloud.colour import read_rgb

    t3 = time.perf_counter()
    images = [read_rgb(p) for p in rec.cameras[0].image_paths]
    t4 = time.perf_counter()
    again = assemble(rec.vertical, traj_t, traj)
    colour_cloud(again, rec.vertical.timestamps, rec.cameras[0], traj_t, traj, load_image=lambda k: images[k])
    t5 = time.perf_counter()
    print(f"  the same with the panoramas decoded beforehand ({t4 - t3:.2f} s for {len(images)}): assembly + "
          f"colouring {t5 - t4:.2f} s, {n / (t5 - t4) / 1e6:.2f} M points/s")
    d = surface_distance(cw, cloud.xyz)
    within = (d < 0.05).mean()
    print(f"distance to the true surfaces: median {100 * np.median(d):.1f} cm, 95th percentile "
          f"{100 * np.percentile(d, 95):.1f} cm; {within:.1%} within 5 cm "
          f"({'meets' if within >= 0.95 else 'misses'} the 95% bar)")
    print(f"coloured {stats['coloured']:,} ({stats['coloured'] / n:.1%}), uncoloured {stats['uncoloured']:,}")
    # the truth of the colours: the true surface point of each beam (cast from the true sensor
    # pose), seen from the true camera pose of the image that coloured the point
    rng = np.random.default_rng(0)
    sel = rng.choice(np.flatnonzero(cloud.coloured), size=min(200_000, int(cloud.coloured.sum())), replace=False)
    v = rec.vertical
    valid = np.isfinite(v.ranges) & (v.ranges >= v.range_min) & (v.ranges <= v.range_max)
    keep = (v.timestamps >= traj_t.min()) & (v.timestamps <= traj_t.max())
    valid &= keep[:, None]
    beam_of = np.nonzero(valid)[1][sel]
    scan_of = cloud.scan_index[sel]
    T_ws = world_from_base(interpolate_poses(gt.timestamps, gt.poses, v.timestamps[scan_of])) @ v.T_base_sensor
    a = v.angles()[beam_of]
    d_s = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    origins = T_ws[:, :3, 3]
    dirs = np.einsum("nij,nj->ni", T_ws[:, :3, :3], d_s)
    hit = cast(cw, origins, dirs, 1e4)
    true_pts = origins + dirs * hit[0][:, None]
    cam = rec.cameras[0]
    img = cloud.image_index[sel]
    T_wc = world_from_base(interpolate_poses(gt.timestamps, gt.poses, cam.timestamps[img])) @ cam.T_base_camera
    bright = _brightness(world, cam.timestamps[img] - world.rig.start_time)
    truth, sees = seen_colour(cw, T_wc[:, :3, 3], true_pts, bright)
    err = np.linalg.norm(cloud.rgb[sel].astype(float) - truth.astype(float), axis=1)
    print(f"colour error (RGB distance, 0-441) on {len(sel):,} coloured points: median {np.median(err):.1f}, "
          f"mean {err.mean():.1f}, 90th percentile {np.percentile(err, 90):.1f}; the colouring image truly sees "
          f"the point for {sees.mean():.2%} of them; median error where it does {np.median(err[sees]):.1f}, "
          f"where it does not {np.median(err[~sees]) if (~sees).any() else float('nan'):.1f}")


if __name__ == "__main__":
    main()
