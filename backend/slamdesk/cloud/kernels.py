"""The cloud's hot loops, compiled with numba: projecting points into an image (equirectangular
or pinhole with OpenCV distortion), the per-image depth buffer, and the colour lookup.

Camera frames: an equirectangular camera has x forward, y left, z up (column c looks at
longitude pi - 2 pi (c + 0.5) / W, row r at latitude pi / 2 - pi (r + 0.5) / H, the simulator's
and the loop search's convention); a pinhole camera uses OpenCV's optical frame (z forward,
x right, y down) and its distortion order k1 k2 p1 p2 k3.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

EQUIRECTANGULAR = 0
PINHOLE = 1


@njit(cache=True, inline="always")
def _atan2(y, x):
    """atan2 by Abramowitz & Stegun 4.4.49 (|error| < 2e-8 rad, a 1e-6 of a pixel): libm's
    atan2 was half the cost of colouring."""
    ax = abs(x)
    ay = abs(y)
    if ax == 0.0 and ay == 0.0:
        return 0.0
    swap = ay > ax
    q = ax / ay if swap else ay / ax
    q2 = q * q
    a = q * (1.0 + q2 * (-0.3333314528 + q2 * (0.1999355085 + q2 * (-0.1420889944 + q2 * (
        0.1065626393 + q2 * (-0.0752896400 + q2 * (0.0429096138 + q2 * (-0.0161657367 + q2 * 0.0028662257))))))))
    if swap:
        a = 0.5 * math.pi - a
    if x < 0.0:
        a = math.pi - a
    return -a if y < 0.0 else a


@njit(cache=True, inline="always")
def _project(px, py, pz, R, t, kind, intr, W, H):
    """A map point into the image: (u, v, depth, ok). depth is the range for a panorama, z for a
    pinhole camera; (u, v) in pixels, integer values at pixel centres."""
    x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
    y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
    z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
    if kind == EQUIRECTANGULAR:
        rho = math.sqrt(x * x + y * y)
        d = math.sqrt(rho * rho + z * z)
        lon = _atan2(y, x)
        lat = _atan2(z, rho)
        u = (math.pi - lon) * W / (2.0 * math.pi) - 0.5
        v = (0.5 * math.pi - lat) * H / math.pi - 0.5
        if u < -0.5:
            u += W
        elif u >= W - 0.5:
            u -= W
        return u, v, d, d > 0.0
    if z <= 1e-6:
        return 0.0, 0.0, z, False
    a = x / z
    b = y / z
    r2 = a * a + b * b
    radial = 1.0 + intr[4] * r2 + intr[5] * r2 * r2 + intr[8] * r2 * r2 * r2
    ad = a * radial + 2.0 * intr[6] * a * b + intr[7] * (r2 + 2.0 * a * a)
    bd = b * radial + intr[6] * (r2 + 2.0 * b * b) + 2.0 * intr[7] * a * b
    u = intr[0] * ad + intr[2]
    v = intr[1] * bd + intr[3]
    return u, v, z, u >= -0.5 and v >= -0.5 and u < W - 0.5 and v < H - 0.5


@njit(cache=True, inline="always")
def _bilinear(img, u, v, kind, c):
    H = img.shape[0]
    W = img.shape[1]
    u0 = math.floor(u)
    v0 = math.floor(v)
    fu = u - u0
    fv = v - v0
    v0c = min(max(v0, 0), H - 1)
    v1c = min(max(v0 + 1, 0), H - 1)
    if kind == EQUIRECTANGULAR:  # the panorama wraps around
        ua = u0 % W
        ub = (u0 + 1) % W
    else:
        ua = min(max(u0, 0), W - 1)
        ub = min(max(u0 + 1, 0), W - 1)
    top = img[v0c, ua, c] * (1.0 - fu) + img[v0c, ub, c] * fu
    bot = img[v1c, ua, c] * (1.0 - fu) + img[v1c, ub, c] * fu
    return top * (1.0 - fv) + bot * fv


@njit(cache=True, inline="always")
def _cell(u, v, cell, gh, gw):
    a = min(max(int(v + 0.5) // cell, 0), gh - 1)
    b = min(max(int(u + 0.5) // cell, 0), gw - 1)
    return a * gw + b


@njit(cache=True, parallel=True)
def project_window(xyz, lo, hi, R, t, kind, intr, W, H, cell, stride=1):
    """The points lo, lo + stride, ... < hi in the image: pixel u, v, depth (inf where the camera
    cannot see the point: behind a pinhole camera, outside its image) and the depth-buffer cell
    (flat index of the cell x cell blocks)."""
    n = max(0, (hi - lo + stride - 1) // stride)
    gh = (H + cell - 1) // cell
    gw = (W + cell - 1) // cell
    U = np.empty(n)
    V = np.empty(n)
    D = np.empty(n)
    C = np.empty(n, np.int64)
    for j in prange(n):
        i = lo + j * stride
        u, v, d, ok = _project(xyz[i, 0], xyz[i, 1], xyz[i, 2], R, t, kind, intr, W, H)
        U[j] = u
        V[j] = v
        D[j] = d if ok else np.inf
        C[j] = _cell(u, v, cell, gh, gw)
    return U, V, D, C


@njit(cache=True)
def depth_into(Z, D, C):
    """Lower each depth-buffer cell (flat Z) to the nearest depth of the points projected into it."""
    for j in range(D.shape[0]):
        if D[j] < Z[C[j]]:
            Z[C[j]] = D[j]


@njit(cache=True, parallel=True)
def colour_from_image(U, V, D, C, lo, hi, kind, img, Z, tol_abs, tol_rel, min_range, max_range,
                      image_index, best, rgb, source):
    """Points [lo, hi) (projected in U, V, D, C from index lo) that this image sees (no nearer
    point in their depth-buffer cell Z) take its colour where it sees them from nearer than any
    image before (best: the viewing distance so far)."""
    for i in prange(lo, hi):
        j = i - lo
        d = D[j]
        if d < min_range or d > max_range or d >= best[i]:
            continue
        z = Z[C[j]]
        if d > z + max(tol_abs, tol_rel * z):
            continue  # something nearer hides it
        best[i] = d
        for c in range(3):
            rgb[i, c] = np.uint8(min(max(_bilinear(img, U[j], V[j], kind, c) + 0.5, 0.0), 255.0))
        source[i] = image_index


@njit(cache=True, parallel=True)
def place_scans(ranges, angles, poses, R_bs, t_bs, out, scan_of, starts):
    """Every valid (finite) beam into the map frame: sensor (r cos a, r sin a, 0) -> base by the
    mounting -> map by the planar pose (x, y, theta) at the scan's time. `starts` [N + 1] gives
    each scan's first output row (a prefix sum of its valid beams)."""
    N, B = ranges.shape
    for k in prange(N):
        c = math.cos(poses[k, 2])
        s = math.sin(poses[k, 2])
        j = starts[k]
        for b in range(B):
            r = ranges[k, b]
            if not np.isfinite(r):
                continue
            sx = r * math.cos(angles[b])
            sy = r * math.sin(angles[b])
            bx = R_bs[0, 0] * sx + R_bs[0, 1] * sy + t_bs[0]
            by = R_bs[1, 0] * sx + R_bs[1, 1] * sy + t_bs[1]
            bz = R_bs[2, 0] * sx + R_bs[2, 1] * sy + t_bs[2]
            out[j, 0] = c * bx - s * by + poses[k, 0]
            out[j, 1] = s * bx + c * by + poses[k, 1]
            out[j, 2] = bz
            scan_of[j] = k
            j += 1
