"""Writes small ROS 1 / ROS 2 bags with rosbags' own writer, for the reader tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

H_BEAMS, V_BEAMS = 181, 91


def write_bag(path: Path, ros1: bool, n_scans: int = 20, multi_echo_vertical: bool = True,
              vertical_beams: int = V_BEAMS, alternate_layout: bool = False) -> dict:
    """alternate_layout: every second horizontal scan starts half a step later with one beam fewer."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # the noetic store lacks tf2_msgs
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=9)
        ser = ts.serialize_cdr

    def header(t: float, frame: str):
        sec = int(t)
        stamp = Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    Vec = T["geometry_msgs/msg/Vector3"]
    Quat = T["geometry_msgs/msg/Quaternion"]
    Point = T["geometry_msgs/msg/Point"]
    Pose = T["geometry_msgs/msg/Pose"]
    truth = {"h_ranges": [], "v_ranges": [], "stamps": [], "odom": [], "images": []}
    with writer:
        c_h = writer.add_connection("/horizontal_laser_2d", "sensor_msgs/msg/LaserScan", typestore=ts)
        vtype = "sensor_msgs/msg/MultiEchoLaserScan" if multi_echo_vertical else "sensor_msgs/msg/LaserScan"
        c_v = writer.add_connection("/vertical_laser_2d", vtype, typestore=ts)
        c_o = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_img = writer.add_connection("/camera/front/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        c_cmp = writer.add_connection("/camera/pano/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        c_tf = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)

        def tfs(parent, child, xyz, yaw):
            return T["geometry_msgs/msg/TransformStamped"](
                header=header(1000.0, parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=Vec(x=xyz[0], y=xyz[1], z=xyz[2]),
                    rotation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))

        tf = T["tf2_msgs/msg/TFMessage"](transforms=[
            tfs("base_link", "horizontal_laser_link", (0.1, 0.0, 0.3), 0.0),
            tfs("base_link", "vertical_laser_link", (0.0, 0.2, 0.5), math.pi / 2),
            tfs("base_link", "camera_front", (0.2, 0.0, 0.8), 0.0),
        ])
        writer.write(c_tf, int(1000.0 * 1e9), ser(tf, "tf2_msgs/msg/TFMessage"))
        rng = np.random.default_rng(0)
        import cv2

        for k in range(n_scans):
            t = 1000.0 + 0.025 * k + 0.1
            shifted = alternate_layout and k % 2 == 1
            r = rng.uniform(0.5, 10.0, H_BEAMS - shifted).astype(np.float32)
            r[3] = np.inf  # no return
            inc = math.pi / (H_BEAMS - 1)
            scan = T["sensor_msgs/msg/LaserScan"](
                header=header(t, "horizontal_laser_link"), angle_min=-math.pi / 2 + shifted * inc / 2,
                angle_max=math.pi / 2, angle_increment=inc, time_increment=0.0, scan_time=0.025, range_min=0.1,
                range_max=30.0, ranges=r, intensities=np.zeros(0, np.float32))
            writer.write(c_h, int(t * 1e9), ser(scan, "sensor_msgs/msg/LaserScan"))
            rv = rng.uniform(0.5, 5.0, vertical_beams).astype(np.float32)
            if multi_echo_vertical:
                Echo = T["sensor_msgs/msg/LaserEcho"]
                echoes = [Echo(echoes=np.array([x, x + 1.0], np.float32)) for x in rv]
                vs = T["sensor_msgs/msg/MultiEchoLaserScan"](
                    header=header(t, "vertical_laser_link"), angle_min=-math.pi / 4, angle_max=math.pi / 4,
                    angle_increment=(math.pi / 2) / (vertical_beams - 1), time_increment=0.0, scan_time=0.025,
                    range_min=0.1, range_max=30.0, ranges=echoes, intensities=[Echo(echoes=np.zeros(0, np.float32))
                                                                               for _ in rv])
            else:
                vs = T["sensor_msgs/msg/LaserScan"](
                    header=header(t, "vertical_laser_link"), angle_min=-math.pi / 4, angle_max=math.pi / 4,
                    angle_increment=(math.pi / 2) / (vertical_beams - 1), time_increment=0.0, scan_time=0.025,
                    range_min=0.1, range_max=30.0, ranges=rv, intensities=np.zeros(0, np.float32))
            writer.write(c_v, int(t * 1e9), ser(vs, vtype))
            x, y, th = 0.1 * k, 0.02 * k, 0.01 * k
            odo = T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=Vec(x=0.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))
            writer.write(c_o, int(t * 1e9), ser(odo, "nav_msgs/msg/Odometry"))
            truth["h_ranges"].append(r)
            truth["v_ranges"].append(rv)
            truth["stamps"].append(t)
            truth["odom"].append((x, y, th))
            if k % 5 == 0:
                img = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
                im = T["sensor_msgs/msg/Image"](header=header(t, "camera_front"), height=24, width=32, encoding="rgb8",
                                                is_bigendian=0, step=96, data=img.reshape(-1))
                writer.write(c_img, int(t * 1e9), ser(im, "sensor_msgs/msg/Image"))
                pano = rng.integers(0, 255, (16, 32, 3), dtype=np.uint8)
                ok, jpg = cv2.imencode(".png", pano)
                cm = T["sensor_msgs/msg/CompressedImage"](header=header(t, "camera_front"), format="png",
                                                          data=jpg.reshape(-1))
                writer.write(c_cmp, int(t * 1e9), ser(cm, "sensor_msgs/msg/CompressedImage"))
                truth["images"].append((img, pano))
    return truth
