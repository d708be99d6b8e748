"""Ray casting against the world's surfaces (the simulator's only compiled loops).

Surfaces: vertical wall segments (x0, y0, x1, y1, zmin, zmax), vertical cylinders (cx, cy, r,
zmin, zmax), horizontal rectangles (box tops: centre, half sizes, yaw, z), and the floor (z = 0)
and ceiling (z = H, or none outdoors). For each ray the nearest hit gives its distance, the
surface index and the texture coordinates (u, v) in metres on that surface.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

NO_HIT = -1
FLOOR = -2
CEILING = -3


@njit(cache=True, inline="always")
def _on_top(tops, b, x, y):
    """Whether floor-plane point (x, y) lies on horizontal rectangle b; and its local (u, v)."""
    px = x - tops[b, 0]
    py = y - tops[b, 1]
    cth = math.cos(tops[b, 4])
    sth = math.sin(tops[b, 4])
    lx = cth * px + sth * py
    ly = -sth * px + cth * py
    return abs(lx) <= tops[b, 2] and abs(ly) <= tops[b, 3], lx, ly


@njit(cache=True, parallel=True, fastmath=True)
def cast(origins, dirs, segs, seg_u0, cyls, tops, ceiling, max_t):
    """origins, dirs [R, 3] (dirs need not be unit: t is in units of |dir|).

    Returns t [R] (inf if nothing within max_t), kind [R] (0 wall, 1 cylinder, 2 top, FLOOR,
    CEILING, NO_HIT), index [R], u [R], v [R]."""
    R = origins.shape[0]
    T = np.full(R, np.inf)
    kind = np.full(R, NO_HIT, np.int64)
    index = np.full(R, -1, np.int64)
    U = np.zeros(R)
    V = np.zeros(R)
    for r in prange(R):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        best = max_t
        bk = NO_HIT
        bi = -1
        bu = 0.0
        bv = 0.0
        for s in range(segs.shape[0]):
            x0, y0, x1, y1 = segs[s, 0], segs[s, 1], segs[s, 2], segs[s, 3]
            ex = x1 - x0
            ey = y1 - y0
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            wx = x0 - ox
            wy = y0 - oy
            t = (wx * ey - wy * ex) / den
            if t <= 1e-9 or t >= best:
                continue
            a = (wx * dy - wy * dx) / den  # position along the segment, 0..1
            if a < 0.0 or a > 1.0:
                continue
            z = oz + t * dz
            if z < segs[s, 4] or z > segs[s, 5]:
                continue
            best = t
            bk = 0
            bi = s
            bu = seg_u0[s] + a * math.sqrt(ex * ex + ey * ey)
            bv = z
        for c in range(cyls.shape[0]):
            cx, cy, rad = cyls[c, 0], cyls[c, 1], cyls[c, 2]
            fx = ox - cx
            fy = oy - cy
            A = dx * dx + dy * dy
            if A < 1e-18:
                continue
            B = 2.0 * (fx * dx + fy * dy)
            Cc = fx * fx + fy * fy - rad * rad
            disc = B * B - 4.0 * A * Cc
            if disc < 0.0:
                continue
            sq = math.sqrt(disc)
            t = (-B - sq) / (2.0 * A)
            if t <= 1e-9:
                t = (-B + sq) / (2.0 * A)
            if t <= 1e-9 or t >= best:
                continue
            z = oz + t * dz
            if z < cyls[c, 3] or z > cyls[c, 4]:
                continue
            best = t
            bk = 1
            bi = c
            bu = rad * math.atan2(fy + t * dy, fx + t * dx)
            bv = z
        if abs(dz) > 1e-12:
            for b in range(tops.shape[0]):
                t = (tops[b, 5] - oz) / dz
                if t <= 1e-9 or t >= best:
                    continue
                inside, lx, ly = _on_top(tops, b, ox + t * dx, oy + t * dy)
                if not inside:
                    continue
                best = t
                bk = 2
                bi = b
                bu = lx
                bv = ly
            t = -oz / dz  # floor
            if t > 1e-9 and t < best:
                best = t
                bk = FLOOR
                bi = -1
                bu = ox + t * dx
                bv = oy + t * dy
            if ceiling > 0.0:
                t = (ceiling - oz) / dz
                if t > 1e-9 and t < best:
                    best = t
                    bk = CEILING
                    bi = -1
                    bu = ox + t * dx
                    bv = oy + t * dy
        if bk != NO_HIT:
            T[r] = best
            kind[r] = bk
            index[r] = bi
            U[r] = bu
            V[r] = bv
    return T, kind, index, U, V


@njit(cache=True, parallel=True, fastmath=True)
def shade(dirs, kind, index, U, V, segs, seg_app, cyls, cyl_app, top_app, floor_app, ceiling_app, textures, tile,
          sky, brightness, noise_bank, noise_offset):
    """RGB uint8 [R, 3]: the texture of the surface each ray hit, shaded by the angle between
    the ray and the surface (0.55 + 0.45 |cos|), times the lighting, plus pixel noise taken
    from a seeded bank at an offset; sky where a ray hit nothing."""
    R = dirs.shape[0]
    S = textures.shape[1]
    nb = noise_bank.shape[0]
    out = np.empty((R, 3), np.uint8)
    for r in prange(R):
        k = kind[r]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        dn = math.sqrt(dx * dx + dy * dy + dz * dz)
        cr = sky[0]
        cg = sky[1]
        cb = sky[2]
        if k != NO_HIT:
            i = index[r]
            if k == 0:
                a = seg_app[i]
                ex = segs[i, 2] - segs[i, 0]
                ey = segs[i, 3] - segs[i, 1]
                el = math.sqrt(ex * ex + ey * ey)
                cosn = abs(-ey * dx + ex * dy) / (el * dn)
            elif k == 1:
                a = cyl_app[i]
                ang = U[r] / cyls[i, 2]
                cosn = abs(dx * math.cos(ang) + dy * math.sin(ang)) / dn
            else:
                if k == 2:
                    a = top_app[i]
                elif k == FLOOR:
                    a = floor_app
                else:
                    a = ceiling_app
                cosn = abs(dz) / dn
            fu = U[r] / tile[a, 0]
            fv = V[r] / tile[a, 1]
            tu = int((fu - math.floor(fu)) * S) % S
            tv = int((fv - math.floor(fv)) * S) % S
            s = 0.55 + 0.45 * cosn
            cr = textures[a, S - 1 - tv, tu, 0] * s
            cg = textures[a, S - 1 - tv, tu, 1] * s
            cb = textures[a, S - 1 - tv, tu, 2] * s
        n = noise_bank[(noise_offset + r) % nb]
        out[r, 0] = np.uint8(min(max(cr * brightness + n, 0.0), 255.0))
        out[r, 1] = np.uint8(min(max(cg * brightness + n, 0.0), 255.0))
        out[r, 2] = np.uint8(min(max(cb * brightness + n, 0.0), 255.0))
    return out


@njit(cache=True, parallel=True, fastmath=True)
def cast_panorama(origin, col_dirs, tan_lat, segs, seg_u0, cyls, tops, ceiling, max_s):
    """Ray casting for an equirectangular image, column by column.

    Every pixel of a column has the same azimuth, so the walls and cylinders a column's rays can
    hit are found once per column (horizontal distances s, sorted); each pixel of latitude lat
    then takes the first of them whose height range holds z = z0 + s tan(lat), unless the floor,
    ceiling or a horizontal top is nearer. Same result as `cast`, an order of magnitude faster.

    origin [3]; col_dirs [W, 2] unit horizontal directions (world); tan_lat [H].
    Returns t [H, W] (3D distance along the unit ray), kind, index, u, v as `cast`."""
    H = tan_lat.shape[0]
    W = col_dirs.shape[0]
    T = np.full((H, W), np.inf)
    kind = np.full((H, W), NO_HIT, np.int64)
    index = np.full((H, W), -1, np.int64)
    U = np.zeros((H, W))
    V = np.zeros((H, W))
    ox, oy, oz = origin[0], origin[1], origin[2]
    NS = segs.shape[0] + cyls.shape[0]
    for c in prange(W):
        dx, dy = col_dirs[c, 0], col_dirs[c, 1]
        hs = np.empty(NS)
        hk = np.empty(NS, np.int64)
        hi = np.empty(NS, np.int64)
        hu = np.empty(NS)
        m = 0
        for s in range(segs.shape[0]):
            ex = segs[s, 2] - segs[s, 0]
            ey = segs[s, 3] - segs[s, 1]
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            wx = segs[s, 0] - ox
            wy = segs[s, 1] - oy
            t = (wx * ey - wy * ex) / den
            if t <= 1e-9 or t > max_s:
                continue
            a = (wx * dy - wy * dx) / den
            if a < 0.0 or a > 1.0:
                continue
            hs[m] = t
            hk[m] = 0
            hi[m] = s
            hu[m] = seg_u0[s] + a * math.sqrt(ex * ex + ey * ey)
            m += 1
        for q in range(cyls.shape[0]):
            fx = ox - cyls[q, 0]
            fy = oy - cyls[q, 1]
            B = 2.0 * (fx * dx + fy * dy)
            Cc = fx * fx + fy * fy - cyls[q, 2] * cyls[q, 2]
            disc = B * B - 4.0 * Cc
            if disc < 0.0:
                continue
            sq = math.sqrt(disc)
            t = (-B - sq) / 2.0
            if t <= 1e-9:
                t = (-B + sq) / 2.0
            if t <= 1e-9 or t > max_s:
                continue
            hs[m] = t
            hk[m] = 1
            hi[m] = q
            hu[m] = cyls[q, 2] * math.atan2(fy + t * dy, fx + t * dx)
            m += 1
        # sort the column's hits by distance (insertion sort: a few dozen)
        for i in range(1, m):
            j = i
            while j > 0 and hs[j - 1] > hs[j]:
                hs[j - 1], hs[j] = hs[j], hs[j - 1]
                hk[j - 1], hk[j] = hk[j], hk[j - 1]
                hi[j - 1], hi[j] = hi[j], hi[j - 1]
                hu[j - 1], hu[j] = hu[j], hu[j - 1]
                j -= 1
        for r in range(H):
            tl = tan_lat[r]
            # the nearest horizontal surface along this ray, as a horizontal distance
            sp = np.inf
            pk = NO_HIT
            pi = -1
            if tl < -1e-12:
                sp = oz / -tl
                pk = FLOOR
            elif tl > 1e-12 and ceiling > 0.0:
                sp = (ceiling - oz) / tl
                pk = CEILING
            pu = 0.0
            pv = 0.0
            if abs(tl) > 1e-12:
                for b in range(tops.shape[0]):
                    s = (tops[b, 5] - oz) / tl
                    if s <= 1e-9 or s >= sp:
                        continue
                    inside, lx, ly = _on_top(tops, b, ox + s * dx, oy + s * dy)
                    if not inside:
                        continue
                    sp = s
                    pk = 2
                    pi = b
                    pu = lx
                    pv = ly
            if pk == FLOOR or pk == CEILING:
                pu = ox + sp * dx
                pv = oy + sp * dy
            sec = math.sqrt(1.0 + tl * tl)  # 3D distance per unit of horizontal distance
            done = False
            for i in range(m):
                s = hs[i]
                if s >= sp:
                    break
                z = oz + s * tl
                if hk[i] == 0:
                    zmin, zmax = segs[hi[i], 4], segs[hi[i], 5]
                else:
                    zmin, zmax = cyls[hi[i], 3], cyls[hi[i], 4]
                if z < zmin or z > zmax:
                    continue
                T[r, c] = s * sec
                kind[r, c] = hk[i]
                index[r, c] = hi[i]
                U[r, c] = hu[i]
                V[r, c] = z
                done = True
                break
            if not done and pk != NO_HIT and sp * sec <= max_s * sec:
                T[r, c] = sp * sec
                kind[r, c] = pk
                index[r, c] = pi
                U[r, c] = pu
                V[r, c] = pv
    return T, kind, index, U, V


@njit(cache=True, parallel=True, fastmath=True)
def surface_distance(points, segs, cyls, tops, ceiling):
    """Distance [P] from each 3D point to the nearest surface of the world (walls as vertical
    rectangles, cylinder mantles, horizontal tops, the floor, the ceiling): ground truth for
    judging a cloud."""
    P = points.shape[0]
    out = np.empty(P)
    for p in prange(P):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        best = abs(z)
        if ceiling > 0.0:
            best = min(best, abs(z - ceiling))
        for s in range(segs.shape[0]):
            ex = segs[s, 2] - segs[s, 0]
            ey = segs[s, 3] - segs[s, 1]
            L2 = ex * ex + ey * ey
            a = 0.0 if L2 < 1e-18 else ((x - segs[s, 0]) * ex + (y - segs[s, 1]) * ey) / L2
            a = min(max(a, 0.0), 1.0)
            qx = segs[s, 0] + a * ex - x
            qy = segs[s, 1] + a * ey - y
            dz = max(segs[s, 4] - z, 0.0, z - segs[s, 5])
            best = min(best, math.sqrt(qx * qx + qy * qy + dz * dz))
        for c in range(cyls.shape[0]):
            rho = math.sqrt((x - cyls[c, 0]) ** 2 + (y - cyls[c, 1]) ** 2)
            dr = abs(rho - cyls[c, 2])
            dz = max(cyls[c, 3] - z, 0.0, z - cyls[c, 4])
            best = min(best, math.sqrt(dr * dr + dz * dz))
        for b in range(tops.shape[0]):
            _, lx, ly = _on_top(tops, b, x, y)
            ox = max(abs(lx) - tops[b, 2], 0.0)
            oy = max(abs(ly) - tops[b, 3], 0.0)
            dz = z - tops[b, 5]
            best = min(best, math.sqrt(ox * ox + oy * oy + dz * dz))
        out[p] = best
    return out
