"""Cloud writers: PLY (binary, plyfile), LAS/LAZ (laspy, 16-bit RGB), E57 (pye57).

Every writer keeps the points' full precision: PLY stores float64, LAS scaled integers at
0.1 mm around the cloud's centre, E57 float32 in a local frame whose pose (the centre) the file
carries, so survey coordinates of millions of metres survive. Points that no image saw are
marked, never painted black: PLY and LAS carry a `coloured` flag per point; E57 puts them in a
second scan without colour fields (pye57 cannot write isColorInvalid).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cloud.assembly import Cloud

CLOUD_FORMATS = ("ply", "las", "laz", "e57")


def write_cloud(cloud: Cloud, path: str | Path) -> Path:
    """Write `cloud` in the format its suffix names (.ply, .las, .laz, .e57)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in CLOUD_FORMATS:
        raise ValueError(f"{path}: unknown cloud format {fmt!r}; expected one of {', '.join(CLOUD_FORMATS)}")
    if len(cloud) == 0:
        raise ValueError(f"{path}: the cloud has no points")
    path.parent.mkdir(parents=True, exist_ok=True)
    {"ply": write_ply, "las": write_las, "laz": write_las, "e57": write_e57}[fmt](cloud, path)
    return path


PLY_VERTEX = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                       ("coloured", "u1"), ("scan", "<i4")])
PLY_COMMENT = "slamdesk cloud: map frame, metres; coloured=0: no image saw the point"


def write_ply_from_file(cloud_file: str | Path, path: str | Path, rows: int = 1 << 20) -> Path:
    """write_ply of a saved cloud (Cloud.save), read and written a million points at a time, so
    that an hour's cloud does not have to fit in memory twice; the same bytes as write_ply."""
    from ..npz import iter_npz_rows, npz_shape

    path = Path(path)
    names = ("xyz", "rgb", "coloured", "scan_index")
    n = npz_shape(cloud_file, "coloured")[0]
    if n == 0:
        raise ValueError(f"{path}: the cloud has no points")
    path.parent.mkdir(parents=True, exist_ok=True)
    props = "".join(f"property {t} {name}\n" for name, t in (("x", "double"), ("y", "double"), ("z", "double"),
                                                              ("red", "uchar"), ("green", "uchar"),
                                                              ("blue", "uchar"), ("coloured", "uchar"),
                                                              ("scan", "int")))
    with open(path, "wb") as f:
        f.write(f"ply\nformat binary_little_endian 1.0\ncomment {PLY_COMMENT}\nelement vertex {n}\n{props}"
                "end_header\n".encode("ascii"))
        for c in iter_npz_rows(cloud_file, names, rows):
            v = np.empty(len(c["coloured"]), PLY_VERTEX)
            v["x"], v["y"], v["z"] = c["xyz"].T
            v["red"], v["green"], v["blue"] = c["rgb"].T
            v["coloured"] = c["coloured"]
            v["scan"] = c["scan_index"]
            f.write(v.tobytes())
    return path


def write_ply(cloud: Cloud, path: Path) -> None:
    from plyfile import PlyData, PlyElement

    v = np.empty(len(cloud), dtype=PLY_VERTEX)
    v["x"], v["y"], v["z"] = cloud.xyz.T
    v["red"], v["green"], v["blue"] = cloud.rgb.T
    v["coloured"] = cloud.coloured
    v["scan"] = cloud.scan_index
    PlyData([PlyElement.describe(v, "vertex")], text=False,
            comments=[PLY_COMMENT]).write(str(path))


def write_las(cloud: Cloud, path: Path) -> None:
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = np.round(cloud.xyz.mean(axis=0), 3)
    header.scales = np.array([1e-4, 1e-4, 1e-4])
    header.add_extra_dim(laspy.ExtraBytesParams(name="coloured", type=np.uint8,
                                                description="1: coloured from an image"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
    rgb16 = cloud.rgb.astype(np.uint16) * 257  # 8-bit -> 16-bit, 255 -> 65535
    las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    las.point_source_id = np.minimum(cloud.scan_index, 65535).astype(np.uint16)
    las.coloured = cloud.coloured.astype(np.uint8)
    las.write(str(path))  # .laz compresses (the lazrs backend)


def write_e57(cloud: Cloud, path: Path) -> None:
    import pye57

    if path.exists():
        path.unlink()  # libE57 refuses to overwrite
    centre = np.round(cloud.xyz.mean(axis=0), 3)
    with pye57.E57(str(path), mode="w") as e57:
        for name, sel in (("coloured", cloud.coloured), ("uncoloured", ~cloud.coloured)):
            if not sel.any():
                continue
            local = cloud.xyz[sel] - centre
            data = {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2]}
            if name == "coloured":
                data.update(colorRed=cloud.rgb[sel, 0], colorGreen=cloud.rgb[sel, 1], colorBlue=cloud.rgb[sel, 2])
            e57.write_scan_raw(data, name=name, rotation=np.array([1.0, 0.0, 0.0, 0.0]), translation=centre)
