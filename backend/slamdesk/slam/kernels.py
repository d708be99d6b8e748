"""The hot loops of the particle filter, compiled with numba. Nothing else in slamdesk is jitted.

Maps are copy-on-write tile maps. All particles share one pool of tiles C[s, a, b, :], cell
(a, b) of tile slot s, in float32 channels (one cell's data in 16 contiguous bytes, for the
cache): 0 hit count, 1 miss count (exact up to 2^24), 2 and 3 the sums of the hit points' x and
y offsets from the cell corner in metres (the mean hit point gives sub-cell precision, as in
GMapping); REF[s] counts the particle tables that point at slot s,
and each particle p has a table TAB[p, u, v] -> slot (-1: no tile) of tile (ti0 + u, tj0 + v)
in the global tile index space (the tables grow along each axis on its own: a survey down a long
street needs a long table, not a square one). Writing to a tile that another particle shares copies it first.

Cells are global indices i = floor(x / res) + half (half = N / 2), tiles ti = i // n.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import config as _numba_config
from numba import njit, prange

# OpenMP first: the TBB that pip's tbb wheel brings can be older than numba accepts (it warns)
_numba_config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]  # type: ignore[attr-defined]

# No "free check" (refusing a cell whose neighbour one step back along the beam is occupied):
# a noisy laser (3 cm on a UTM-30LX) spreads a wall over 2-3 cells of 5 cm, the check would then
# match only the front cell, whose mean hit point lies ~2 cm in front of the wall, and each scan
# inserted at the pose it gave would push the walls further (a map that comes out short).
# The surface near an endpoint is fitted to the hits around it weighed by a Gaussian of this
# many cells (score_pose): on a curved surface (a post) the unweighed mean of the window lies
# inside it and pulls the match towards it (docs/slam.md has the measurements).
SURFACE_SIGMA_CELLS = 0.5
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no 'nnan': NaN marks no return


class TileMap(NamedTuple):
    """What the matching kernels read of the tile maps: T, one particle's table [U, V] (or, for
    the kernels over every particle, all the tables [P, U, V]), ti0, tj0 the tile indices of
    T[0, 0], C the tile pool, tiles 2**shift cells wide, res metres a cell, half the cell index of 0."""
    T: np.ndarray
    ti0: int
    tj0: int
    C: np.ndarray
    shift: int
    res: float
    half: int


def as_ranges(ranges: np.ndarray) -> np.ndarray:
    """Ranges as the kernels take them: float32, as every reader stores them (the same array when
    it is). A kernel is compiled, and cached, once per argument type: float64 ranges would compile
    each kernel again, for about a minute."""
    return np.asarray(ranges, np.float32)


class Beams(NamedTuple):
    """A scan's beams to match: ranges (NaN: no return) and their directions in the sensor frame."""
    ranges: np.ndarray
    cosa: np.ndarray
    sina: np.ndarray


class Likelihood(NamedTuple):
    """How a beam scores against the map: cells with p(occupied) >= occ_thr are surfaces, looked
    for `kernel` cells either side; score exp(-d^2 / sigma2_score), log-likelihood -d^2 /
    sigma2_lik, null_lik for a beam that finds no surface."""
    occ_thr: float
    kernel: int
    sigma2_score: float
    sigma2_lik: float
    null_lik: float


@njit(cache=True, inline="always")
def _slot2(T, ti0, tj0, ti, tj):
    u = ti - ti0
    v = tj - tj0
    if u < 0 or v < 0 or u >= T.shape[0] or v >= T.shape[1]:
        return -1
    return T[u, v]


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _surface_near(T, ti0, tj0, C, shift, mask, res, inv_res, half, inv_w2, hx, hy, occ_thr, kernel, lti, ltj, lsl):
    """The surface that the hits in the (2k+1)^2 window around the endpoint (hx, hy) make, and
    the endpoint's squared distance to it (1e30: no surface). Returns (distance^2, ex, ey, ux,
    uy, kind, lti, ltj, lsl): the endpoint's offset (ex, ey) from the surface's centre, the
    surface's direction (ux, uy; not unit) and kind 1 (a point: the distance is to the centre)
    or 2 (a line: the distance is across it), 0 for no surface; lti, ltj, lsl: the last tile
    looked up, carried from one beam to the next."""
    hi = int(math.floor(hx * inv_res)) + half
    hj = int(math.floor(hy * inv_res)) + half
    sw = 0.0
    sm = 0.0
    sx = 0.0
    sy = 0.0
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    cells = 0
    ox = hx - (hi - half) * res  # the endpoint from its cell's corner, as the hit means
    oy = hy - (hj - half) * res
    sv = 0.0  # the hits' counts weighed by closeness to the endpoint
    for xx in range(-kernel, kernel + 1):
        ci = hi + xx
        ti = ci >> shift
        a = ci & mask
        for yy in range(-kernel, kernel + 1):
            cj = hj + yy
            tj = cj >> shift
            if ti != lti or tj != ltj:
                lti = ti
                ltj = tj
                lsl = _slot2(T, ti0, tj0, ti, tj)
            if lsl < 0:
                continue
            b = cj & mask
            h = C[lsl, a, b, 0]
            if h == 0:
                continue
            # the cell's mean hit point, relative to the endpoint's cell corner
            mx = (ci - hi) * res + C[lsl, a, b, 2] / h
            my = (cj - hj) * res + C[lsl, a, b, 3] / h
            sw += h
            sm += C[lsl, a, b, 1]
            dd = (mx - ox) * (mx - ox) + (my - oy) * (my - oy)
            wv = h * math.exp(-dd * inv_w2)
            sv += wv
            sx += wv * mx
            sy += wv * my
            sxx += wv * mx * mx
            sxy += wv * mx * my
            syy += wv * my * my
            cells += 1
    best = 1e30
    ex = 0.0
    ey = 0.0
    ux = 0.0
    uy = 0.0
    kind = 0
    if cells > 0 and sw > occ_thr * (sw + sm):
        # The surface near the endpoint: the mean and the spread of all the hits in the
        # window, weighed by their counts (an NDT cell centred on the endpoint). All of
        # them: the cells in front of a wall fail an occupancy test (the beams that pass
        # them), so the occupied cells' hits alone lie behind it, and matches come out
        # ahead of the truth. Where the hits lie along a line, the distance is to that
        # line (point to plane): to the nearest hit point the score would peak where a
        # beam repeats an earlier scan's beam, i.e. at the earlier pose, and matches along
        # a wall would be pulled back. The hits are also weighed by their closeness to the
        # endpoint (SURFACE_SIGMA_CELLS): on a curved surface the mean of a window's hits
        # lies inside it (by the window's half-width squared over six radii: 5 mm on a
        # post of 20 cm), which pulled every match towards the posts and pillars in view,
        # most of them ahead of the rig (a scan matched against the scans behind it along
        # a wall with posts: 7.0 mm ahead; weighed: 0.4 mm).
        cx = sx / sv
        cy = sy / sv
        ex = hx - ((hi - half) * res + cx)
        ey = hy - ((hj - half) * res + cy)
        best = ex * ex + ey * ey
        kind = 1
        if cells > 1:
            vxx = sxx / sv - cx * cx
            vxy = sxy / sv - cx * cy
            vyy = syy / sv - cy * cy
            tr = 0.5 * (vxx + vyy)
            dt = math.sqrt(max(0.25 * (vxx - vyy) ** 2 + vxy * vxy, 0.0))
            l1 = tr + dt
            l2 = tr - dt
            if l1 > 4.0 * max(l2, 0.0) and l1 > 0.04 * res * res:
                # the minor axis: perpendicular to the major eigenvector
                if abs(vxy) > 1e-12:
                    ux = l1 - vyy
                    uy = vxy
                elif vxx >= vyy:
                    ux = 1.0
                    uy = 0.0
                else:
                    ux = 0.0
                    uy = 1.0
                cr = ex * uy - ey * ux
                best = cr * cr / (ux * ux + uy * uy)
                kind = 2
    return best, ex, ey, ux, uy, kind, lti, ltj, lsl


@njit(cache=True, fastmath=FASTMATH)
def score_pose(tm, px, py, pth, beams, lik):
    """Score and log-likelihood of a scan at a sensor pose against one particle's map (tm: a
    TileMap of its table).

    For each beam: its distance to the surface that the hits in the (2k+1)^2 window around
    its endpoint make (_surface_near). Returns (score, loglik, matched).
    """
    return _score_beams(tm, px, py, pth, beams, lik, np.empty(0, np.bool_))


@njit(cache=True, fastmath=FASTMATH)
def beams_on_surfaces(tm, px, py, pth, beams, lik):
    """Which of a scan's beams, at a sensor pose, end near a surface of the map (bool per beam;
    False for no return): the beams that count in its match."""
    on = np.zeros(beams[0].shape[0], np.bool_)
    _score_beams(tm, px, py, pth, beams, lik, on)
    return on


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _score_beams(tm, px, py, pth, beams, lik, on):
    """score_pose's loop; `on` (empty, or one per beam) gets whether each beam found a surface."""
    T, ti0, tj0, C, shift, res, half = tm
    ranges, cosa, sina = beams
    occ_thr, kernel, sigma2_score, sigma2_lik, null_lik = lik
    mask = (1 << shift) - 1
    inv_res = 1.0 / res
    inv_w2 = 1.0 / (2.0 * (SURFACE_SIGMA_CELLS * res) ** 2)
    c = math.cos(pth)
    s = math.sin(pth)
    score = 0.0
    loglik = 0.0
    matched = 0
    lti = -1
    ltj = -1
    lsl = -1
    keep = on.shape[0] > 0
    for k in range(ranges.shape[0]):
        r = ranges[k]
        if not (r == r):  # NaN: no return
            continue
        hx = px + r * (c * cosa[k] - s * sina[k])
        hy = py + r * (s * cosa[k] + c * sina[k])
        best, _, _, _, _, _, lti, ltj, lsl = _surface_near(T, ti0, tj0, C, shift, mask, res, inv_res, half, inv_w2, hx, hy,
                                                         occ_thr, kernel, lti, ltj, lsl)
        if best < 1e29:
            score += math.exp(-best / sigma2_score)
            loglik += -best / sigma2_lik
            matched += 1
            if keep:
                on[k] = True
        else:
            loglik += null_lik
    return score, loglik, matched


@njit(cache=True, inline="always")
def _move(bx, by, bth, mv, ld, ad):
    """Hill-climb move mv (0-5: +x, -x, +y, -y, +theta, -theta); mv ^ 1 undoes mv."""
    if mv == 0:
        return bx + ld, by, bth
    if mv == 1:
        return bx - ld, by, bth
    if mv == 2:
        return bx, by + ld, bth
    if mv == 3:
        return bx, by - ld, bth
    if mv == 4:
        return bx, by, bth + ad
    return bx, by, bth - ad


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _score_move(tm, bx, by, bth, mv, back, ld, ad, beams, lik):
    """The score of hill-climb move mv; -1 for the move back to where the last move came from
    (not tried: it scores what that pose scored, less than now)."""
    if mv == back:
        return -1.0
    tx, ty, tth = _move(bx, by, bth, mv, ld, ad)
    sc, _, _ = score_pose(tm, tx, ty, tth, beams, lik)
    return sc


@njit(cache=True, inline="always")
def _after_round(bx, by, bth, best, scores, back, ld, ad, refinement):
    """A round's outcome: the best move that beats `best` (the first in move order on a tie)
    taken, or the steps halved. Returns (bx, by, bth, best, back, ld, ad, refinement)."""
    taken = -1
    cbest = best
    for mv in range(6):
        if mv != back and scores[mv] > cbest:
            cbest = scores[mv]
            taken = mv
    if taken >= 0:
        bx, by, bth = _move(bx, by, bth, taken, ld, ad)
        return bx, by, bth, cbest, taken ^ 1, ld, ad, refinement
    return bx, by, bth, best, -1, ld * 0.5, ad * 0.5, refinement + 1


@njit(cache=True, fastmath=FASTMATH)
def hill_climb(tm, x0, y0, th0, beams, lik, lstep, astep, iterations, polish):
    """GMapping's optimiser: try +-lstep in x and y and +-astep in theta, keep the best move,
    halve the steps when no move helps, stop after `iterations` halvings (or 400 scores); then
    `polish` Gauss-Newton steps (gauss_newton_polish; 0: none)."""
    bx, by, bth = x0, y0, th0
    best, _, _ = score_pose(tm, bx, by, bth, beams, lik)
    ld, ad, refinement, evals, back = lstep, astep, 0, 1, -1
    scores = np.empty(6)
    while refinement <= iterations and evals < 400:
        for mv in range(6):
            scores[mv] = _score_move(tm, bx, by, bth, mv, back, ld, ad, beams, lik)
        evals += 6  # the move not tried counts too: the cap stays where it was
        bx, by, bth, best, back, ld, ad, refinement = _after_round(bx, by, bth, best, scores, back, ld, ad,
                                                                   refinement)
    if polish > 0:
        bx, by, bth, best = gauss_newton_polish(tm, bx, by, bth, best, beams, lik, 2 * ld, 2 * ad, polish)
    return bx, by, bth, best


@njit(cache=True, fastmath=FASTMATH)
def normal_equations(tm, px, py, pth, beams, lik, k0, k1, out):
    """Beams k0..k1-1 at sensor pose (px, py, pth): their score, and the Gauss-Newton normal
    equations of the distances to their surfaces, each beam weighed by its score (IRLS of a
    Welsch loss, towards the hill climb's peak; each surface is held where it is, though it moves
    with the endpoint, so the steps fall short of it: docs/speed.md), added to
    out[0:10] = (H00, H01, H02, H11, H12, H22, g0, g1, g2, score). A line's residual is the
    distance across it, a point's the two offsets."""
    T, ti0, tj0, C, shift, res, half = tm
    ranges, cosa, sina = beams
    occ_thr, kernel, sigma2_score, _, _ = lik
    mask = (1 << shift) - 1
    inv_res = 1.0 / res
    inv_w2 = 1.0 / (2.0 * (SURFACE_SIGMA_CELLS * res) ** 2)
    c = math.cos(pth)
    s = math.sin(pth)
    lti = -1
    ltj = -1
    lsl = -1
    for k in range(k0, k1):
        r = ranges[k]
        if not (r == r):
            continue
        dx = r * (c * cosa[k] - s * sina[k])
        dy = r * (s * cosa[k] + c * sina[k])
        best, ex, ey, ux, uy, kind, lti, ltj, lsl = _surface_near(T, ti0, tj0, C, shift, mask, res, inv_res, half, inv_w2,
                                                                  px + dx, py + dy, occ_thr, kernel, lti, ltj, lsl)
        if best > 1e29:
            continue
        w = math.exp(-best / sigma2_score)
        out[9] += w
        if kind == 2:  # across the line: normal n, d(endpoint)/d(theta) = (-dy, dx)
            nn = 1.0 / math.sqrt(ux * ux + uy * uy)
            nx = uy * nn
            ny = -ux * nn
            rr = ex * nx + ey * ny
            j2 = -dy * nx + dx * ny
            out[0] += w * nx * nx
            out[1] += w * nx * ny
            out[2] += w * nx * j2
            out[3] += w * ny * ny
            out[4] += w * ny * j2
            out[5] += w * j2 * j2
            out[6] += w * nx * rr
            out[7] += w * ny * rr
            out[8] += w * j2 * rr
        else:  # to the point: both offsets
            out[0] += w
            out[2] += w * -dy
            out[3] += w
            out[4] += w * dx
            out[5] += w * (dx * dx + dy * dy)
            out[6] += w * ex
            out[7] += w * ey
            out[8] += w * (-dy * ex + dx * ey)


@njit(cache=True, inline="always")
def _gauss_newton_step(q, ld, ad):
    """The damped step -(H + 1e-3 diag(H))^-1 g from normal_equations' sums q, shortened to
    within (ld, ad) of where it starts (a direction the beams hardly fix has a tiny curvature:
    undamped, the step along it would be anything). Returns (dx, dy, dth)."""
    a = q[0] * 1.001 + 1e-9
    b = q[1]
    cc = q[2]
    d = q[3] * 1.001 + 1e-9
    e = q[4]
    f = q[5] * 1.001 + 1e-9
    # the 3 x 3 symmetric inverse by cofactors
    A = d * f - e * e
    B = -(b * f - cc * e)
    Cc = b * e - cc * d
    det = a * A + b * B + cc * Cc
    if not (det > 1e-30):
        return 0.0, 0.0, 0.0
    D = a * f - cc * cc
    E = -(a * e - b * cc)
    F = a * d - b * b
    g0, g1, g2 = q[6], q[7], q[8]
    sx = -(A * g0 + B * g1 + Cc * g2) / det
    sy = -(B * g0 + D * g1 + E * g2) / det
    st = -(Cc * g0 + E * g1 + F * g2) / det
    k = 1.0
    ln = math.sqrt(sx * sx + sy * sy)
    if ln > ld:
        k = ld / ln
    if abs(st) * k > ad:
        k = ad / abs(st)
    return sx * k, sy * k, st * k


@njit(cache=True, fastmath=FASTMATH)
def gauss_newton_polish(tm, x, y, th, best, beams, lik, ld, ad, iterations):
    """From a climb's end (its pose and score; ld, ad its last steps), Gauss-Newton steps on the
    beams' surfaces, each kept only if it scores higher (else the reach is halved): the last
    millimetres that the climb's finer halvings would spend most of its scores on."""
    n = beams.ranges.shape[0]
    q = np.zeros(10)
    normal_equations(tm, x, y, th, beams, lik, 0, n, q)
    t = np.zeros(10)
    for _ in range(iterations):
        sx, sy, st = _gauss_newton_step(q, ld, ad)
        if abs(sx) + abs(sy) < 1e-4 and abs(st) < 1e-4:
            break
        t[:] = 0.0
        normal_equations(tm, x + sx, y + sy, th + st, beams, lik, 0, n, t)
        if t[9] > best:
            x += sx
            y += sy
            th += st
            best = t[9]
            q[:] = t
        else:
            ld *= 0.5
            ad *= 0.5
    return x, y, th, best


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def _normal_equations_parallel(tm, x, y, th, beams, lik, out):
    """normal_equations over all beams, the two halves on the two cores."""
    n = beams.ranges.shape[0]
    parts = np.zeros((2, 10))
    for h in prange(2):
        normal_equations(tm, x, y, th, beams, lik, h * n // 2, (h + 1) * n // 2, parts[h])
    out[:] = parts[0] + parts[1]


@njit(cache=True, fastmath=FASTMATH)
def gauss_newton_polish_parallel(tm, x, y, th, best, beams, lik, ld, ad, iterations):
    """gauss_newton_polish with each pose's beams on both cores (a single scan: LiDAR odometry)."""
    q = np.zeros(10)
    _normal_equations_parallel(tm, x, y, th, beams, lik, q)
    t = np.zeros(10)
    for _ in range(iterations):
        sx, sy, st = _gauss_newton_step(q, ld, ad)
        if abs(sx) + abs(sy) < 1e-4 and abs(st) < 1e-4:
            break
        _normal_equations_parallel(tm, x + sx, y + sy, th + st, beams, lik, t)
        if t[9] > best:
            x += sx
            y += sy
            th += st
            best = t[9]
            q[:] = t
        else:
            ld *= 0.5
            ad *= 0.5
    return x, y, th, best


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def hill_climb_parallel(tm, x0, y0, th0, beams, lik, lstep, astep, iterations, polish):
    """hill_climb with each round's moves scored in parallel: the same climb, for a single scan
    (LiDAR odometry) where the cores are otherwise idle. Not for use inside a prange."""
    bx, by, bth = x0, y0, th0
    best, _, _ = score_pose(tm, bx, by, bth, beams, lik)
    ld, ad, refinement, evals, back = lstep, astep, 0, 1, -1
    scores = np.empty(6)
    while refinement <= iterations and evals < 400:
        for mv in prange(6):
            scores[mv] = _score_move(tm, bx, by, bth, mv, back, ld, ad, beams, lik)
        evals += 6
        bx, by, bth, best, back, ld, ad, refinement = _after_round(bx, by, bth, best, scores, back, ld, ad,
                                                                   refinement)
    if polish > 0:
        bx, by, bth, best = gauss_newton_polish_parallel(tm, bx, by, bth, best, beams, lik, 2 * ld, 2 * ad,
                                                         polish)
    return bx, by, bth, best


@njit(cache=True, fastmath=FASTMATH)
def likelihood_gaussian(tm, mx, my, mth, beams, lik, dxy, dth, prior_x, prior_y, prior_th, prior_ix, prior_iy,
                        prior_ith, mount):
    """The improved proposal around a scan-match mode (Grisetti et al. 2007, eq. 15-18).

    Samples a 3x3x3 grid around the mode (base pose mx, my, mth), weighs each sample by
    p(z | m, x) p(x | x', u) (the motion prior as a Gaussian with inverse variances prior_i*),
    and returns the Gaussian's mean, covariance and log eta (the normaliser, the new weight's
    factor). `mount` is the sensor pose in the base frame."""
    logs = np.empty(27)
    xs = np.empty((27, 3))
    k = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for cth in range(-1, 2):
                x = mx + a * dxy
                y = my + b * dxy
                th = mth + cth * dth
                cc = math.cos(th)
                ss = math.sin(th)
                sx = x + cc * mount[0] - ss * mount[1]
                sy = y + ss * mount[0] + cc * mount[1]
                _, ll, _ = score_pose(tm, sx, sy, th + mount[2], beams, lik)
                ex = x - prior_x
                ey = y - prior_y
                eth = math.atan2(math.sin(th - prior_th), math.cos(th - prior_th))
                lp = -0.5 * (ex * ex * prior_ix + ey * ey * prior_iy + eth * eth * prior_ith)
                logs[k] = ll + lp
                xs[k, 0] = x
                xs[k, 1] = y
                xs[k, 2] = th
                k += 1
    m = logs.max()
    w = np.exp(logs - m)
    eta = w.sum()
    w /= eta
    mu = np.zeros(3)
    for k in range(27):
        mu += w[k] * xs[k]
    cov = np.zeros((3, 3))
    for k in range(27):
        d = xs[k] - mu
        for i in range(3):
            for j in range(3):
                cov[i, j] += w[k] * d[i] * d[j]
    return mu, cov, m + math.log(eta)


@njit(cache=True, parallel=True)
def match_particles(tms, pred, beams, mount, lik, lstep, astep, iterations, polish):
    """Scan-match every particle from its predicted base pose (in parallel: maps are read-only here;
    tms: a TileMap of every particle's table). Returns base poses [P, 3], scores [P] and
    matched-beam counts [P]."""
    TAB, ti0, tj0, C, shift, res, half = tms
    P = pred.shape[0]
    out = np.empty((P, 3))
    scores = np.empty(P)
    matched = np.empty(P, np.int64)
    for p in prange(P):
        x, y, th = pred[p, 0], pred[p, 1], pred[p, 2]
        c = math.cos(th)
        s = math.sin(th)
        sx = x + c * mount[0] - s * mount[1]
        sy = y + s * mount[0] + c * mount[1]
        tm = TileMap(TAB[p], ti0, tj0, C, shift, res, half)
        bx, by, bth, sc = hill_climb(tm, sx, sy, th + mount[2], beams, lik, lstep, astep, iterations, polish)
        _, _, mt = score_pose(tm, bx, by, bth, beams, lik)
        # back from the sensor pose to the base pose
        bth_base = bth - mount[2]
        c = math.cos(bth_base)
        s = math.sin(bth_base)
        out[p, 0] = bx - (c * mount[0] - s * mount[1])
        out[p, 1] = by - (s * mount[0] + c * mount[1])
        out[p, 2] = bth_base
        scores[p] = sc
        matched[p] = mt
    return out, scores, matched


@njit(cache=True, parallel=True)
def propose_particles(tms, modes, pred, prior_ivar, beams, lik, dxy, dth, mount):
    """likelihood_gaussian for every particle, in parallel (tms: a TileMap of every particle's
    table). Returns mu [P, 3], cov [P, 3, 3], log_eta [P]."""
    TAB, ti0, tj0, C, shift, res, half = tms
    P = modes.shape[0]
    mu = np.empty((P, 3))
    cov = np.empty((P, 3, 3))
    log_eta = np.empty(P)
    for p in prange(P):
        m, c, le = likelihood_gaussian(TileMap(TAB[p], ti0, tj0, C, shift, res, half), modes[p, 0], modes[p, 1],
                                       modes[p, 2], beams, lik, dxy, dth, pred[p, 0], pred[p, 1], pred[p, 2],
                                       prior_ivar[p, 0], prior_ivar[p, 1], prior_ivar[p, 2], mount)
        mu[p] = m
        cov[p] = c
        log_eta[p] = le
    return mu, cov, log_eta


@njit(cache=True)
def adopt_tables(TAB, parents, REF, FREE, nfree):
    """Resampling: particle p takes a copy of parent[p]'s table. Reference counts follow; slots
    no table points at any more go back to the free list. Returns (new TAB, nfree)."""
    P = TAB.shape[0]
    NEW = np.empty_like(TAB)
    for p in range(P):
        NEW[p] = TAB[parents[p]]
    for p in range(P):
        for u in range(TAB.shape[1]):
            for v in range(TAB.shape[2]):
                s = NEW[p, u, v]
                if s >= 0:
                    REF[s] += 1
                s = TAB[p, u, v]
                if s >= 0:
                    REF[s] -= 1
    for p in range(P):
        for u in range(TAB.shape[1]):
            for v in range(TAB.shape[2]):
                s = TAB[p, u, v]
                if s >= 0 and REF[s] == 0:
                    REF[s] = -1  # mark once
                    FREE[nfree] = s
                    nfree += 1
    for p in range(P):
        for u in range(TAB.shape[1]):
            for v in range(TAB.shape[2]):
                s = TAB[p, u, v]
                if s >= 0 and REF[s] == -1:
                    REF[s] = 0
    return NEW, nfree


@njit(cache=True)
def clear_table(TAB, p, REF, FREE, nfree):
    """Particle (or local map) p lets go of all its tiles. Returns nfree."""
    for u in range(TAB.shape[1]):
        for v in range(TAB.shape[2]):
            s = TAB[p, u, v]
            if s >= 0:
                REF[s] -= 1
                if REF[s] == 0:
                    FREE[nfree] = s
                    nfree += 1
                TAB[p, u, v] = -1
    return nfree


@njit(cache=True, fastmath=FASTMATH)
def correlative_search(tm, x0, y0, th0, beams, lik, window_xy, step_xy, window_th, step_th):
    """Brute-force search of a window around a sensor pose; returns the best (x, y, theta, score)."""
    nx = int(window_xy / step_xy)
    nt = int(window_th / step_th)
    bx, by, bth = x0, y0, th0
    best = -1.0
    for it in range(-nt, nt + 1):
        th = th0 + it * step_th
        for ix in range(-nx, nx + 1):
            for iy in range(-nx, nx + 1):
                x = x0 + ix * step_xy
                y = y0 + iy * step_xy
                sc, _, _ = score_pose(tm, x, y, th, beams, lik)
                if sc > best:
                    best = sc
                    bx, by, bth = x, y, th
    return bx, by, bth, best


@njit(cache=True)
def _own_slot(T, ti0, tj0, ti, tj, C, REF, FREE, j, first, stride, block):
    """The slot of tile (ti, tj) that this particle may write, for the parallel integration:
    its own if nobody shares it, else a copy (copy on write). The reference counts are read, never
    written (they are recounted afterwards). New slots come from this particle's share of the free
    list, FREE[first - stride * j] for its j-th new slot, j < block: the particles' shares are
    interleaved, so that every particle takes the lowest free slots first and the pool's pages
    that are ever touched stay as few as the tiles in use (in blocks one after the other, the
    last particle's reached 29 blocks past them: 370 MiB more in an hour's district). Returns
    (slot, j); slot -1 if the tile is outside the table or the share is used up."""
    u = ti - ti0
    v = tj - tj0
    if u < 0 or v < 0 or u >= T.shape[0] or v >= T.shape[1]:
        return -1, j
    sl = T[u, v]
    if sl >= 0 and REF[sl] == 1:
        return sl, j
    if j == block:
        return -1, j
    new = FREE[first - stride * j]
    j += 1
    if sl >= 0:
        C[new] = C[sl]
    else:
        C[new] = 0.0
    REF[new] = 1  # a fresh slot of this particle's share: nobody else sees it
    T[u, v] = new
    return new, j


@njit(cache=True, fastmath=FASTMATH)
def _integrate_one(T, ti0, tj0, C, REF, FREE, first, stride, block, shift, res, half, sx, sy, sth, ranges, cosa,
                   sina, max_free, max_hit, chord_sin):
    """One scan ray-cast into one particle's map: free space up to `max_free`, the hits up to
    `max_hit` (>= max_free), and the cells between two neighbouring beams' hits marked along
    their chord where it meets the beams at an angle whose sine is at least `chord_sin` (> 1:
    never): a surface, not the gap between an edge and what lies behind it. Hits alone are as
    far apart as the beams (1 degree: 0.5 m at 30 m), and a later scan's hits, at other points
    of the same wall, find nothing there but near where an earlier scan's beams fell, i.e. at
    the earlier pose: the match slides back along the wall. Returns how many new slots it took
    (_own_slot)."""
    j = 0
    mask = (1 << shift) - 1
    inv_res = 1.0 / res
    c = math.cos(sth)
    s = math.sin(sth)
    i0 = int(math.floor(sx * inv_res)) + half
    j0 = int(math.floor(sy * inv_res)) + half
    last_hit, fx, fy = -2, 0.0, 0.0  # the last beam whose hit was marked, and that hit
    for k in range(ranges.shape[0]):
        r = ranges[k]
        if not (r == r):
            continue
        dx = c * cosa[k] - s * sina[k]
        dy = s * cosa[k] + c * sina[k]
        hx = sx + r * dx
        hy = sy + r * dy
        rf = min(r, max_free)
        i1 = int(math.floor((sx + rf * dx) * inv_res)) + half
        j1 = int(math.floor((sy + rf * dy) * inv_res)) + half
        hi = int(math.floor(hx * inv_res)) + half
        hj = int(math.floor(hy * inv_res)) + half
        di = abs(i1 - i0)
        dj = abs(j1 - j0)
        si = 1 if i1 > i0 else -1
        sj = 1 if j1 > j0 else -1
        err = di - dj
        ci, cj = i0, j0
        last_ti, last_tj, sl = -1 << 40, -1 << 40, -1
        while True:
            if ci == hi and cj == hj:
                break
            ti = ci >> shift
            tj = cj >> shift
            if ti != last_ti or tj != last_tj:
                sl, j = _own_slot(T, ti0, tj0, ti, tj, C, REF, FREE, j, first, stride, block)
                last_ti, last_tj = ti, tj
            if sl >= 0:
                C[sl, ci & mask, cj & mask, 1] += 1
            if ci == i1 and cj == j1:
                break
            e2 = 2 * err
            if e2 > -dj:
                err -= dj
                ci += si
            if e2 < di:
                err += di
                cj += sj
        if r <= max_hit:
            sl, j = _own_slot(T, ti0, tj0, hi >> shift, hj >> shift, C, REF, FREE, j, first, stride, block)
            if sl >= 0:
                a = hi & mask
                b = hj & mask
                C[sl, a, b, 0] += 1
                C[sl, a, b, 2] += hx - (hi - half) * res
                C[sl, a, b, 3] += hy - (hj - half) * res
            if last_hit == k - 1 and chord_sin <= 1.0:
                # the beams' angle apart, and the chord between their hits
                dth = abs(math.atan2(sina[k] * cosa[k - 1] - cosa[k] * sina[k - 1],
                                     cosa[k] * cosa[k - 1] + sina[k] * sina[k - 1]))
                chord = math.hypot(hx - fx, hy - fy)
                if chord * chord_sin <= min(r, ranges[k - 1]) * dth:
                    j = _mark_chord(T, ti0, tj0, C, REF, FREE, first, stride, block, shift, res, half, fx, fy, hx,
                                    hy, j)
            last_hit, fx, fy = k, hx, hy
    return j


@njit(cache=True, fastmath=FASTMATH)
def _mark_chord(T, ti0, tj0, C, REF, FREE, first, stride, block, shift, res, half, ax, ay, bx, by, j):
    """The cells strictly between hits a and b marked as hits, each at the chord's point nearest
    its centre; returns j (_own_slot)."""
    mask = (1 << shift) - 1
    inv_res = 1.0 / res
    i0 = int(math.floor(ax * inv_res)) + half
    j0 = int(math.floor(ay * inv_res)) + half
    i1 = int(math.floor(bx * inv_res)) + half
    j1 = int(math.floor(by * inv_res)) + half
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    di = abs(i1 - i0)
    dj = abs(j1 - j0)
    si = 1 if i1 > i0 else -1
    sj = 1 if j1 > j0 else -1
    err = di - dj
    ci, cj = i0, j0
    while True:
        e2 = 2 * err
        if e2 > -dj:
            err -= dj
            ci += si
        if e2 < di:
            err += di
            cj += sj
        if ci == i1 and cj == j1:
            break
        cx = (ci - half + 0.5) * res
        cy = (cj - half + 0.5) * res
        t = min(max(((cx - ax) * dx + (cy - ay) * dy) / L2, 0.0), 1.0) if L2 > 0 else 0.0
        sl, j = _own_slot(T, ti0, tj0, ci >> shift, cj >> shift, C, REF, FREE, j, first, stride, block)
        if sl >= 0:
            a = ci & mask
            b = cj & mask
            C[sl, a, b, 0] += 1
            C[sl, a, b, 2] += ax + t * dx - (ci - half) * res
            C[sl, a, b, 3] += ay + t * dy - (cj - half) * res
    return j


@njit(cache=True, parallel=True)
def integrate_particles(TAB, ti0, tj0, C, REF, FREE, nfree, block, shift, res, half, sensors, ranges, cosa,
                        sina, max_free, max_hit, chord_sin):
    """Ray-cast one scan into every particle's map, in parallel (each particle p at sensors[p]):
    free space up to `max_free`, the hits up to `max_hit`, neighbouring hits joined where their
    chord is a surface (`chord_sin`, _integrate_one).

    Particle p draws new tiles from its own share of the free list's last P * block entries
    (every P-th, _own_slot); shared tiles are copied by every particle that writes to them. Afterwards the reference counts are recounted from the
    tables, which also frees the shared tiles that all their sharers copied. Returns
    (FREE, nfree, exhausted): exhausted is True if some block ran out (then some of that scan
    was not written: the caller reserves enough to make this not happen)."""
    P = sensors.shape[0]
    exhausted = np.zeros(P, np.bool_)
    for p in prange(P):
        # FREE ends with the lowest free slots (recount): particle p's j-th is FREE[nfree - 1 - p - P j]
        taken = _integrate_one(TAB[p], ti0, tj0, C, REF, FREE, nfree - 1 - p, P, block, shift, res, half,
                               sensors[p, 0], sensors[p, 1], sensors[p, 2], ranges, cosa, sina, max_free, max_hit, chord_sin)
        exhausted[p] = taken == block
    FREE, nfree = recount(TAB, REF, C.shape[0])
    return FREE, nfree, exhausted.any()


@njit(cache=True)
def scan_tile_box(px, py, th, ranges, angles, max_free, step, res, half, n):
    """The cells and tiles a scan from sensor pose (px, py, th) reaches, its rays sampled every
    `step` metres up to min(range, max_free): (i_min, j_min, i_max, j_max, tiles touched)."""
    inv = 1.0 / res
    i_min = j_min = 1 << 62
    i_max = j_max = -(1 << 62)
    K = int(math.ceil(max_free / step)) + 1
    B = ranges.shape[0]
    ci = np.empty(B * K, np.int64)
    cj = np.empty(B * K, np.int64)
    m = 0
    for b in range(B):
        r = ranges[b]
        if not math.isfinite(r):
            continue
        r = min(r, max_free)
        c = math.cos(angles[b] + th)
        s = math.sin(angles[b] + th)
        for k in range(K):
            d = min(k * step, r)
            ci[m] = int(math.floor((px + d * c) * inv)) + half
            cj[m] = int(math.floor((py + d * s) * inv)) + half
            m += 1
    if m == 0:
        ci[0] = int(math.floor(px * inv)) + half
        cj[0] = int(math.floor(py * inv)) + half
        m = 1
    for q in range(m):
        i_min = min(i_min, ci[q])
        i_max = max(i_max, ci[q])
        j_min = min(j_min, cj[q])
        j_max = max(j_max, cj[q])
    t0i = i_min // n
    t0j = j_min // n
    seen = np.zeros((i_max // n - t0i + 1, j_max // n - t0j + 1), np.bool_)
    tiles = 0
    for q in range(m):
        a = ci[q] // n - t0i
        b = cj[q] // n - t0j
        if not seen[a, b]:
            seen[a, b] = True
            tiles += 1
    return i_min, j_min, i_max, j_max, tiles


@njit(cache=True)
def recount(TAB, REF, slots):
    """Reference counts from the tables, and the free list of every slot nobody points at."""
    REF[:] = 0
    for p in range(TAB.shape[0]):
        for u in range(TAB.shape[1]):
            for v in range(TAB.shape[2]):
                s = TAB[p, u, v]
                if s >= 0:
                    REF[s] += 1
    FREE = np.empty(slots, np.int64)
    nfree = 0
    for s in range(slots - 1, -1, -1):
        if REF[s] == 0:
            FREE[nfree] = s
            nfree += 1
    return FREE, nfree


@njit(cache=True, fastmath=FASTMATH)
def field_search(F, ox, oy, res, x0, y0, th0, ranges, cosa, sina, window_xy, step_xy, window_th, step_th):
    """Correlative search on a dense likelihood field F[i, j] (cell (i, j) has its corner at
    (ox + i res, oy + j res)), as in Olson's real-time correlative scan matching: for each
    rotation the beam endpoints are computed once, and each translation costs one lookup per
    beam. Returns the best sensor pose (x, y, theta) and its mean field value."""
    nx = int(window_xy / step_xy)
    nt = int(window_th / step_th)
    nb = ranges.shape[0]
    px = np.empty(nb)
    py = np.empty(nb)
    inv = 1.0 / res
    W, H = F.shape[0], F.shape[1]
    bx, by, bth = x0, y0, th0
    best = -1.0
    valid = 0
    for k in range(nb):
        if ranges[k] == ranges[k]:
            valid += 1
    if valid == 0:
        return bx, by, bth, 0.0
    for it in range(-nt, nt + 1):
        th = th0 + it * step_th
        c = math.cos(th)
        s = math.sin(th)
        for k in range(nb):
            r = ranges[k]
            px[k] = r * (c * cosa[k] - s * sina[k])
            py[k] = r * (s * cosa[k] + c * sina[k])
        for ix in range(-nx, nx + 1):
            x = x0 + ix * step_xy
            for iy in range(-nx, nx + 1):
                y = y0 + iy * step_xy
                sc = 0.0
                for k in range(nb):
                    if not (px[k] == px[k]):
                        continue
                    i = int(math.floor((x + px[k] - ox) * inv))
                    j = int(math.floor((y + py[k] - oy) * inv))
                    if i >= 0 and j >= 0 and i < W and j < H:
                        sc += F[i, j]
                if sc > best:
                    best = sc
                    bx, by, bth = x, y, th
    return bx, by, bth, best / valid


@njit(cache=True, parallel=True)
def refine_poses(tm, sensor_poses, ranges, cosa, sina, lik, lstep, astep, iterations, polish):
    """Hill-climb many scans (ranges [N, beams]) against one map, in parallel. Returns (sensor
    poses [N, 3], matched beams [N])."""
    N = sensor_poses.shape[0]
    out = np.empty((N, 3))
    matched = np.zeros(N, np.int64)
    for n in prange(N):
        beams = Beams(ranges[n], cosa, sina)
        x, y, th, _ = hill_climb(tm, sensor_poses[n, 0], sensor_poses[n, 1], sensor_poses[n, 2], beams, lik,
                                 lstep, astep, iterations, polish)
        _, _, mt = score_pose(tm, x, y, th, beams, lik)
        out[n, 0] = x
        out[n, 1] = y
        out[n, 2] = th
        matched[n] = mt
    return out, matched


@njit(cache=True)
def count_scans_dense(H, M, stamp_h, stamp_m, i0, j0, half, res, sensor_poses, ranges, cosa, sina, max_free,
                      first_id):
    """Add scans to dense hit and miss counts H, M [I, J] whose cell (0, 0) is global cell (i0, j0).

    The same counts as grid.scan_cells (the reference): per scan, each cell it hits counts one
    hit, and each cell its rays cross (sampled every half cell up to the end point, or up to
    max_free), and that it does not hit, one miss. stamp_h / stamp_m remember the last scan id
    that counted a cell, so a cell counts once per scan without clearing anything."""
    inv = 1.0 / res
    step = res * 0.5
    I, J = H.shape[0], H.shape[1]
    B = ranges.shape[1]
    dxs = np.empty(B)
    dys = np.empty(B)
    for s in range(sensor_poses.shape[0]):
        sid = first_id + s
        px = sensor_poses[s, 0]
        py = sensor_poses[s, 1]
        c = math.cos(sensor_poses[s, 2])
        sn = math.sin(sensor_poses[s, 2])
        for k in range(B):  # the hits first: a cell this scan hits is never one of its misses
            dxs[k] = c * cosa[k] - sn * sina[k]
            dys[k] = sn * cosa[k] + c * sina[k]
            r = ranges[s, k]
            if not (r == r):
                continue
            i = int(math.floor((px + r * dxs[k]) * inv)) + half - i0
            j = int(math.floor((py + r * dys[k]) * inv)) + half - j0
            if 0 <= i < I and 0 <= j < J and stamp_h[i, j] != sid:
                stamp_h[i, j] = sid
                H[i, j] += 1
        for k in range(B):
            r = ranges[s, k]
            if not (r == r):
                continue
            for t in range(int(min(r, max_free) / step)):
                d = t * step
                i = int(math.floor((px + d * dxs[k]) * inv)) + half - i0
                j = int(math.floor((py + d * dys[k]) * inv)) + half - j0
                if 0 <= i < I and 0 <= j < J and stamp_h[i, j] != sid and stamp_m[i, j] != sid:
                    stamp_m[i, j] = sid
                    M[i, j] += 1


@njit(cache=True)
def range_noise(ranges):
    """The scan's range noise (standard deviation, m), from the median absolute second difference
    of neighbouring ranges (on a surface the beams cross finely, r[j-1] - 2 r[j] + r[j+1] is
    noise of variance 6 sigma^2); 0 with fewer than 10 such triples."""
    n = ranges.shape[0]
    d = np.empty(max(n - 2, 0))
    m = 0
    for j in range(1, n - 1):
        v = ranges[j - 1] - 2.0 * ranges[j] + ranges[j + 1]
        if v == v:
            d[m] = abs(v)
            m += 1
    if m < 10:
        return 0.0
    return 1.4826 * np.median(d[:m]) / math.sqrt(6.0)


@njit(cache=True, inline="always")
def _line_at_beam(ranges, cosa, sina, k, a, b, keep):
    """The least-squares line v = r + slope u of the coordinate along beam k (v) on the one
    across it (u), of beams a..b with keep[j - a]: (r, slope)."""
    su = 0.0
    sv = 0.0
    suu = 0.0
    suv = 0.0
    m = 0
    for j in range(a, b + 1):
        if not keep[j - a]:
            continue
        cd = cosa[j] * cosa[k] + sina[j] * sina[k]
        sd = sina[j] * cosa[k] - cosa[j] * sina[k]
        u = ranges[j] * sd
        v = ranges[j] * cd
        su += u
        sv += v
        suu += u * u
        suv += u * v
        m += 1
    um = su / m
    vm = sv / m
    var = suu / m - um * um
    slope = (suv / m - um * vm) / var if var > 1e-12 else 0.0
    return vm - slope * um, slope


@njit(cache=True, inline="always")
def _continues(ranges, cosa, sina, j, cot_min, sigma):
    """Is beam j + 1 on beam j's surface: both return, and their ranges differ by no more than a
    surface met at the chord angle makes them (r dtheta cot_min), plus four noise sigmas?"""
    r0 = ranges[j]
    r1 = ranges[j + 1]
    if not (r0 == r0) or not (r1 == r1):
        return False
    dth = abs(math.atan2(sina[j + 1] * cosa[j] - cosa[j + 1] * sina[j], cosa[j + 1] * cosa[j] + sina[j + 1] * sina[j]))
    return abs(r1 - r0) <= min(r0, r1) * dth * cot_min + 4.0 * sigma


@njit(cache=True)
def smooth_ranges(ranges, cosa, sina, idx, half, cot_min):
    """The ranges of beams `idx`, each read off the line fitted to it and its neighbours on the
    same surface, up to `half` beams each side: the least-squares line of the coordinate along
    the beam on the one across it, in the beam's own frame. Range noise lies along the beam, so
    that is the fit that averages it, without bias on a flat surface at any angle.

    Neighbours are on the same surface while each range differs from the next by no more than a
    surface met at the maps' chord angle would make it (r dtheta cot_min) plus four noise sigmas
    (range_noise); beams off the first fit by more than 2.5 sigmas (the far side of a door
    frame's step) are left out of a second. Fewer than 3 beams: the range as it is."""
    n = ranges.shape[0]
    out = np.empty(idx.shape[0], ranges.dtype)
    sigma = range_noise(ranges) if half > 0 else 0.0
    keep = np.ones(2 * half + 1, np.bool_)
    for i in range(idx.shape[0]):
        k = idx[i]
        out[i] = ranges[k]
        if half <= 0 or not (ranges[k] == ranges[k]):
            continue
        a = k
        while a > 0 and k - a < half and _continues(ranges, cosa, sina, a - 1, cot_min, sigma):
            a -= 1
        b = k
        while b < n - 1 and b - k < half and _continues(ranges, cosa, sina, b, cot_min, sigma):
            b += 1
        if b - a + 1 < 3:
            continue
        keep[:] = True
        r, slope = _line_at_beam(ranges, cosa, sina, k, a, b, keep)
        kept = 0
        for j in range(a, b + 1):
            cd = cosa[j] * cosa[k] + sina[j] * sina[k]
            sd = sina[j] * cosa[k] - cosa[j] * sina[k]
            keep[j - a] = abs(ranges[j] * cd - r - slope * ranges[j] * sd) <= 2.5 * sigma
            kept += keep[j - a]
        if kept >= 3 and keep[k - a]:
            r, slope = _line_at_beam(ranges, cosa, sina, k, a, b, keep)
        out[i] = r
    return out


@njit(cache=True)
def surface_at_hits(ranges, cosa, sina, min_chord, max_step):
    """The surface at each hit: |sin| of the angle at which the beam meets it, and its direction
    in the sensor frame (radians in [0, pi)); NaN where no return.

    The surface's direction on either side of a hit is the chord to the nearest hit on that
    side at least `min_chord` away (at most `max_step` beams off: range noise swamps shorter
    chords); of the two sides the steeper counts, so the edge of an object in front of a
    wall keeps its own side. Without a usable chord on either side the beam counts as seen
    head on (1, the surface across the beam)."""
    n = ranges.shape[0]
    out = np.full(n, np.nan)
    direction = np.full(n, np.nan)
    mc2 = min_chord * min_chord
    for k in range(n):
        r = ranges[k]
        if not (r == r):
            continue
        px = r * cosa[k]
        py = r * sina[k]
        best = -1.0
        bx = -sina[k]
        by = cosa[k]
        for side in (-1, 1):
            for j in range(1, max_step + 1):
                q = k + side * j
                if q < 0 or q >= n:
                    break
                rq = ranges[q]
                if not (rq == rq):
                    continue
                tx = rq * cosa[q] - px
                ty = rq * sina[q] - py
                L2 = tx * tx + ty * ty
                if L2 >= mc2 or j == max_step:
                    if L2 > 0:
                        v = abs(cosa[k] * ty - sina[k] * tx) / math.sqrt(L2)
                        if v > best:
                            best = v
                            bx = tx
                            by = ty
                    break
        out[k] = best if best >= 0 else 1.0
        a = math.atan2(by, bx)
        if a < 0:
            a += math.pi
        if a >= math.pi:
            a -= math.pi
        direction[k] = a
    return out, direction


@njit(cache=True)
def scan_normals(ranges, cosa, sina, radius, max_step, min_points, sparse_radius, sparse_max_flatness,
                 sparse_min_points):
    """The surface at each hit from the scan's own hits around it: the principal axes of the
    hits within `radius` (consecutive beams, at most `max_step` either side, the run stopping
    at the first hit further away); where fewer than `min_points` lie within it, the
    `sparse_min_points` nearest within `sparse_radius` (as many either side) if they lie on a
    line (flatness under `sparse_max_flatness`). Returns
    (normals [n, 2], the minor over the major variance [n]) in the sensor frame; NaN where no
    return or no fit.

    A fit over all the hits within ~0.25 m averages out the range noise that tilts a chord
    between two hits (surface_at_hits): along a plain wall the chords' tilts add up to as much
    information along the wall as a door frame gives."""
    n = ranges.shape[0]
    normals = np.full((n, 2), np.nan)
    flatness = np.full(n, np.nan)
    r2 = radius * radius
    for k in range(n):
        r = ranges[k]
        if not (r == r):
            continue
        px = r * cosa[k]
        py = r * sina[k]
        sx = 0.0
        sy = 0.0
        sxx = 0.0
        sxy = 0.0
        syy = 0.0
        m = 0
        for side in (-1, 1):
            for j in range(1 if side == 1 else 0, max_step + 1):
                q = k + side * j
                if q < 0 or q >= n:
                    break
                rq = ranges[q]
                if not (rq == rq):
                    continue
                x = rq * cosa[q]
                y = rq * sina[q]
                if (x - px) * (x - px) + (y - py) * (y - py) > r2:
                    break
                sx += x
                sy += y
                sxx += x * x
                sxy += x * y
                syy += y * y
                m += 1
        sparse = m < min_points
        if sparse:
            # only where the beams themselves are too far apart for `radius` (head on, fewer than
            # min_points within it); hits far apart because the surface is seen at a grazing angle
            # stay unfitted: they do not say where along it the rig is
            q = k + 1 if k + 1 < n else k - 1
            step = abs(math.atan2(sina[q] * cosa[k] - cosa[q] * sina[k], cosa[q] * cosa[k] + sina[q] * sina[k]))
            if r * step * (min_points - 1) <= 2 * radius:
                continue
            # too few hits within `radius` (beams far apart at this range): the `sparse_min_points`
            # nearest by beam within `sparse_radius`, as many on either side, taken as a surface only
            # if they lie on a line: a wall's last beam, with no neighbour on one side, stays unfitted
            sx = px
            sy = py
            sxx = px * px
            sxy = px * py
            syy = py * py
            m = 1
            half = sparse_min_points // 2
            for side in (-1, 1):
                got = 0
                for j in range(1, max_step + 1):
                    q = k + side * j
                    if q < 0 or q >= n or got == half:
                        break
                    rq = ranges[q]
                    if not (rq == rq):
                        continue
                    x = rq * cosa[q]
                    y = rq * sina[q]
                    if (x - px) * (x - px) + (y - py) * (y - py) > sparse_radius * sparse_radius:
                        break
                    sx += x
                    sy += y
                    sxx += x * x
                    sxy += x * y
                    syy += y * y
                    m += 1
                    got += 1
            if m < sparse_min_points:
                continue
        cx = sx / m
        cy = sy / m
        vxx = sxx / m - cx * cx
        vxy = sxy / m - cx * cy
        vyy = syy / m - cy * cy
        tr = 0.5 * (vxx + vyy)
        dt = math.sqrt(max(0.25 * (vxx - vyy) ** 2 + vxy * vxy, 0.0))
        l1 = tr + dt
        l2 = tr - dt
        if abs(vxy) > 1e-15:  # the minor axis
            ux = l2 - vyy
            uy = vxy
        elif vxx <= vyy:
            ux = 1.0
            uy = 0.0
        else:
            ux = 0.0
            uy = 1.0
        f = max(l2, 0.0) / max(l1, 1e-12)
        if sparse and f >= sparse_max_flatness:
            continue
        nn = math.sqrt(ux * ux + uy * uy)
        normals[k, 0] = ux / nn
        normals[k, 1] = uy / nn
        flatness[k] = f
    return normals, flatness
