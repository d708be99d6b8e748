"""Buildings nobody tuned on: `builtin:random` (`slamdesk simulate builtin:random --seed N`,
`slamdesk generate-world --seed N`).

A small grammar over axis-aligned free space: a ring of corridors (often longer than the LiDAR's
range), an optional cross corridor (two T junctions and a second loop), offices behind doorways
(furniture inside, the same look in every office), halls with pillars or open, dead-end spurs
walked out and back, door recesses on some corridor walls and none on others (corridors that
are plain to the LiDAR), walls that are plain, repeated or distinct to the camera, targets on
walls and on tripods, a walked path of a lap and more. The rig's horizontal LiDAR (the lasers
slamdesk meets: 180 to 1,081 beams, 0.25 to 1 degree steps, 25 to 80 m), its mount offset and
whether there is wheel odometry are drawn too.

The walls are the boundary of the union of the free-space rectangles, so the building is
closed and the path (which runs on the rectangles' centre lines) never crosses a wall. Seeds
below 1000 are for tuning; 1000-1019 are bench/generalisation.py's and must not be used to
choose a default; 2000-2019 are a second held-out set (docs/benchmarks.md), only ever judged on."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from .world import Appearance, Box, Cylinder, LidarModel, Pause, Rig, RigPath, SurveyTarget, Wall, World

WALL_GAP = 0.2  # wall thickness between an office and its corridor (the doorway's depth)
CLEARANCE = 0.45  # the path keeps this far from every wall, box and pillar
# (name, share, the horizontal LiDAR): the paper's rig and the lasers of the public logs
LASERS = [
    ("Hokuyo UTM-30LX 270° 0.25° 30 m", 0.4, LidarModel()),
    ("SICK LMS 180° 1° 80 m", 0.2, LidarModel(fov_deg=180.0, beams=181, rate_hz=15.0, range_max=80.0,
                                               range_noise=0.02)),
    ("SICK LMS 180° 0.5° 50 m", 0.2, LidarModel(fov_deg=180.0, beams=361, rate_hz=15.0, range_max=50.0,
                                                 range_noise=0.02)),
    ("360° 1° 25 m", 0.2, LidarModel(fov_deg=359.0, beams=360, rate_hz=10.0, range_max=25.0, range_noise=0.02)),
]


@dataclass
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float
    kind: str  # corridor | room | hall | spur | doorway | recess
    look: str  # the appearance of the walls that bound it

    def grown(self, d: float) -> "Rect":
        return Rect(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d, self.kind, self.look)

    def overlaps(self, o: "Rect") -> bool:
        return self.x0 < o.x1 and o.x0 < self.x1 and self.y0 < o.y1 and o.y0 < self.y1

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


class _Side:
    """One side of the ring in its own frame: `a` along the walking direction (counter-clockwise),
    `b` across it, positive outwards, 0 on the centre line."""

    def __init__(self, name, origin, along, out, length, width):
        self.name, self.origin, self.along, self.out = name, origin, along, out
        self.length, self.width = length, width

    def xy(self, a: float, b: float) -> tuple[float, float]:
        return (self.origin[0] + a * self.along[0] + b * self.out[0], self.origin[1] + a * self.along[1] + b * self.out[1])

    def rect(self, a0, a1, b0, b1, kind, look) -> Rect:
        (xa, ya), (xb, yb) = self.xy(a0, b0), self.xy(a1, b1)
        return Rect(min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb), kind, look)


def generate_world(seed: int) -> World:
    """A building drawn from the grammar; the same seed always gives the same world."""
    rnd = random.Random(seed)
    u = rnd.uniform
    W, H = round(u(18.0, 48.0), 1), round(u(10.0, 24.0), 1)  # the ring's outer size
    widths = {s: round(u(1.8, 3.4), 2) for s in ("south", "east", "north", "west")}
    ws, we, wn, ww = widths["south"], widths["east"], widths["north"], widths["west"]
    # per side: what the camera sees (distinct posters, one repeated brick, featureless) and
    # whether the LiDAR finds door recesses along it
    looks = {}
    for k, s in enumerate(("south", "east", "north", "west")):
        looks[s] = rnd.choices([f"posters-{k}", "bricks", "plain"], [0.45, 0.25, 0.3])[0]
    sides = {
        "south": _Side("south", (0.0, ws / 2), (1, 0), (0, -1), W, ws),
        "east": _Side("east", (W - we / 2, 0.0), (0, 1), (1, 0), H, we),
        "north": _Side("north", (W, H - wn / 2), (-1, 0), (0, 1), W, wn),
        "west": _Side("west", (ww / 2, H), (0, -1), (-1, 0), H, ww),
    }
    free = [Rect(0, 0, W, ws, "corridor", looks["south"]), Rect(W - we, 0, W, H, "corridor", looks["east"]),
            Rect(0, H - wn, W, H, "corridor", looks["north"]), Rect(0, 0, ww, H, "corridor", looks["west"])]
    features: list[str] = [f"ring {W:g} x {H:g} m, corridors {min(widths.values()):.1f}-{max(widths.values()):.1f} m wide"]
    # a cross corridor from the south side to the north one: two T junctions, a second loop
    cross = None
    if rnd.random() < 0.5 and W > 16:
        wc = round(u(1.6, 3.0), 2)
        cx = round(u(0.35, 0.65) * W, 2)
        cross = (cx, wc)
        free.append(Rect(cx - wc / 2, ws, cx + wc / 2, H - wn, "corridor", rnd.choice(["bricks", "plain", "posters-4"])))
        features.append(f"a cross corridor {wc:.1f} m wide at x = {cx:.1f}")
    boxes: list[Box] = []
    pillars: list[Cylinder] = []
    excursions: dict[str, list[tuple[float, list[tuple[float, float]]]]] = {s: [] for s in sides}
    entered: list[Rect] = []  # rooms and halls the path goes into (tripods go there)
    taken: dict[str, list[tuple[float, float]]] = {s: [] for s in sides}
    perpendicular = {"south": (ww, we), "east": (ws, wn), "north": (we, ww), "west": (wn, ws)}

    def place(side: _Side, length: float) -> float | None:
        """An along-position for a feature `length` long, clear of the corners, the cross
        corridor's junctions and the side's other features."""
        lo = perpendicular[side.name][0] + 1.0
        hi = side.length - perpendicular[side.name][1] - 1.0 - length
        if hi <= lo:
            return None
        for _ in range(20):
            a = round(rnd.uniform(lo, hi), 2)
            if any(a < t1 + 1.0 and t0 < a + length + 1.0 for t0, t1 in taken[side.name]):
                continue
            if cross is not None and side.name in ("south", "north"):
                xa, xb = sorted((side.xy(a, 0)[0], side.xy(a + length, 0)[0]))
                if xa < cross[0] + cross[1] / 2 + 1.0 and cross[0] - cross[1] / 2 - 1.0 < xb:
                    continue
            return a
        return None

    def clear(r: Rect, parent: Rect, also=()) -> bool:
        g = r.grown(WALL_GAP)
        return not any(g.overlaps(o) for o in free if o is not parent and all(o is not x for x in also))

    parent_of = {s: free[k] for k, s in enumerate(("south", "east", "north", "west"))}
    # offices: a room behind a doorway, on the outer side of the ring or inside the block
    n_offices = rnd.randint(1, 4)
    made = 0
    for _ in range(n_offices * 4):
        if made == n_offices:
            break
        side = sides[rnd.choice(list(sides))]
        rw, rd, dw = round(u(3.0, 6.0), 2), round(u(3.0, 5.0), 2), round(u(0.9, 1.2), 2)
        a = place(side, rw)
        if a is None:
            continue
        inward = rnd.random() < 0.35
        sgn = -1.0 if inward else 1.0
        edge = side.width / 2
        b0, b1 = sgn * (edge + WALL_GAP), sgn * (edge + WALL_GAP + rd)
        room = side.rect(a, a + rw, b0, b1, "room", "office")
        ad = round(a + u(0.3, rw - dw - 0.3), 2)
        door = side.rect(ad, ad + dw, sgn * edge, b0, "doorway", "door")
        if not clear(room, parent_of[side.name], also=(door,)):
            continue
        free += [room, door]
        taken[side.name].append((a, a + rw))
        made += 1
        enter = rnd.random() < 0.7
        dc = ad + dw / 2
        centre = (a + rw / 2, (b0 + b1) / 2)
        if enter:
            inside = (dc, b0 + sgn * 0.8)
            excursions[side.name].append((dc, [(dc, 0.0), inside, centre, inside, (dc, 0.0)]))
            entered.append(room)
        # a desk and a cabinet against the far wall, clear of the path in
        for k in range(rnd.randint(1, 2)):
            bw, bd = round(u(0.8, 1.4), 2), round(u(0.5, 0.7), 2)
            ab = a + 0.1 + (rw - bw - 0.2) * (0.0 if k == 0 else 1.0)
            far = b1 - sgn * (0.05 + bd)
            x0, y0 = side.xy(ab, far)
            x1, y1 = side.xy(ab + bw, b1 - sgn * 0.05)
            box = Box(center=((x0 + x1) / 2, (y0 + y1) / 2), size=(abs(x1 - x0), abs(y1 - y0), round(u(0.7, 1.6), 2)),
                      appearance="furniture")
            boxes.append(box)
    features.append(f"{made} offices behind doorways ({sum(r.kind == 'room' for r in entered)} entered)")
    # a hall off one side: open floor, with pillars or without
    if rnd.random() < 0.6:
        side = sides[rnd.choice(list(sides))]
        L, D = round(u(8.0, 14.0), 2), round(u(6.0, 11.0), 2)
        a = place(side, L)
        if a is not None:
            edge = side.width / 2
            hall = side.rect(a, a + L, edge, edge + D, "hall", rnd.choice(["posters-5", "bricks", "plain"]))
            if clear(hall, parent_of[side.name]):
                free.append(hall)
                taken[side.name].append((a, a + L))
                path_in = [(a + 2.0, 0.0), (a + 2.0, edge + D - 1.5), (a + L - 2.0, edge + D - 1.5), (a + L - 2.0, 0.0)]
                excursions[side.name].append((a + 2.0, path_in))
                entered.append(hall)
                n_p = 0
                if rnd.random() < 0.7:
                    step, r = round(u(3.0, 4.5), 2), round(u(0.2, 0.35), 2)
                    legs = [(side.xy(*p), side.xy(*q)) for p, q in zip(path_in[:-1], path_in[1:])]
                    pa = a + step / 2
                    while pa < a + L - 0.5:
                        pb = edge + step / 2
                        while pb < edge + D - 0.5:
                            c = side.xy(pa, pb)
                            if min(point_segment_distance(c, p, q) for p, q in legs) > r + 0.9 and pb > edge + r + 0.8:
                                pillars.append(Cylinder(center=c, radius=r, appearance="pillar"))
                                n_p += 1
                            pb += step
                        pa += step
                features.append(f"a hall {L:.0f} x {D:.0f} m " + (f"with {n_p} pillars" if n_p else "(open floor)"))
    # dead ends: a narrow spur walked out and back (no loop closes there)
    n_spurs = 0
    for _ in range(rnd.randint(0, 2)):
        side = sides[rnd.choice(list(sides))]
        sw, sl = round(u(1.3, 2.0), 2), round(u(4.0, 10.0), 2)
        a = place(side, sw)
        if a is None:
            continue
        edge = side.width / 2
        spur = side.rect(a, a + sw, edge, edge + sl, "spur", rnd.choice(["plain", "bricks"]))
        if not clear(spur, parent_of[side.name]):
            continue
        free.append(spur)
        taken[side.name].append((a, a + sw))
        mid = a + sw / 2
        excursions[side.name].append((mid, [(mid, 0.0), (mid, edge + sl - 1.0), (mid, 0.0)]))
        n_spurs += 1
    if n_spurs:
        features.append(f"{n_spurs} dead-end spur{'s' if n_spurs > 1 else ''}")
    # door recesses (closed doors 0.15 m deep) on some corridor walls: what lets a LiDAR fix the
    # position along a corridor; a side without any is plain to the LiDAR
    plain_sides = []
    for name, side in sides.items():
        if rnd.random() < 0.35:
            plain_sides.append(name)
            continue
        for _ in range(rnd.randint(1, 4)):
            a = place(side, 1.0)
            if a is None:
                break
            sgn = 1.0 if rnd.random() < 0.6 else -1.0
            edge = side.width / 2
            rec = side.rect(a, a + 1.0, sgn * edge, sgn * (edge + 0.15), "recess", "door")
            if clear(rec, parent_of[name]):
                free.append(rec)
                taken[name].append((a, a + 1.0))
    if plain_sides:
        long = [s for s in plain_sides if sides[s].length > 30.0]
        features.append(f"plain to the LiDAR: {', '.join(plain_sides)} side" + ("s" if len(plain_sides) > 1 else "")
                        + (f" ({', '.join(long)} longer than 30 m)" if long else ""))
    walls = _boundary(free)
    # the path: a lap counter-clockwise with the excursions, then a second loop (through the
    # cross corridor, or along the first side and a half again)
    corner = {"south": sides["south"].xy(ww / 2, 0), "east": sides["east"].xy(ws / 2, 0),
              "north": sides["north"].xy(we / 2, 0), "west": sides["west"].xy(wn / 2, 0)}
    wp = [corner["south"]]
    for name in ("south", "east", "north", "west"):
        side = sides[name]
        for _, visit in sorted(excursions[name]):
            wp += [side.xy(*p) for p in visit]
        nxt = {"south": "east", "east": "north", "north": "west", "west": "south"}[name]
        wp.append(corner[nxt])
    if cross is not None:
        wp += [(cross[0], ws / 2), (cross[0], H - wn / 2), corner["west"], corner["south"], (W / 2, ws / 2)]
        features.append("walked: a lap with the excursions, then the west loop through the cross corridor")
    else:
        wp += [corner["east"], sides["east"].xy(H / 2, 0)]
        features.append("walked: a lap with the excursions, then a quarter and more again")
    wp = _dedupe(wp)
    speed = round(u(1.0, 1.5), 2)
    # targets: on walls the path passes, and on tripods in the rooms and halls it enters
    targets = _targets(rnd, walls, wp, entered, pillars, boxes)
    tripods = [Cylinder(center=(t.x, t.y), radius=0.05, height=round(t.z - 0.05, 2), appearance="tripod")
               for t in targets if t.id.startswith("P")]
    name, _, laser = rnd.choices(LASERS, [w for _, w, _ in LASERS])[0]
    odometry = rnd.random() < 0.5
    mount = (round(u(0.0, 0.3), 3), round(u(-0.05, 0.05), 3), 1.0)
    features.append(f"rig: {name}, mounted at x {mount[0]:.2f} y {mount[1]:+.2f} m, "
                    + ("with wheel odometry" if odometry else "no odometry"))
    ap = {f"posters-{k}": Appearance(style="posters", seed=seed * 10 + k) for k in range(6)}
    ap.update({"bricks": Appearance(style="bricks", seed=seed * 10 + 7, colour=(160, 90, 70), tile_size=(2.0, 2.0)),
               "plain": Appearance(style="plain", seed=1, colour=(205, 205, 200)),
               "office": Appearance(style="posters", seed=seed * 10 + 8, tile_size=(3.0, 2.5)),
               "door": Appearance(style="shopfront", seed=7, colour=(120, 80, 50), tile_size=(1.2, 2.2)),
               "tripod": Appearance(style="plain", seed=2, colour=(230, 200, 40))})
    return World(
        name=f"random-{seed}",
        description="; ".join(features),
        ceiling_height=round(u(2.6, 3.5), 2),
        appearances=ap,
        walls=walls,
        boxes=boxes,
        cylinders=pillars + tripods,
        targets=targets,
        path=RigPath(waypoints=wp, speed=speed, pauses=[Pause(waypoint=0, seconds=2.0)]),
        rig=Rig(horizontal=laser, horizontal_mount_xyz=mount, odometry=odometry),
    )


# which rectangle's look a cell's walls take where rectangles overlap: a doorway's like a door,
# a room's like the room, before the hall or corridor it opens onto
_LOOK_RANK = {"doorway": 0, "recess": 0, "room": 1, "spur": 2, "hall": 2, "corridor": 3}


def _boundary(free: list[Rect]) -> list[Wall]:
    """The walls: every edge between a free and a solid cell of the grid the rectangles' edges
    make, merged along straight runs of one look."""
    xs = sorted({v for r in free for v in (r.x0, r.x1)})
    ys = sorted({v for r in free for v in (r.y0, r.y1)})
    owner = {}
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            cx, cy = (xs[i] + xs[i + 1]) / 2, (ys[j] + ys[j + 1]) / 2
            inside = [r for r in free if r.contains(cx, cy)]
            if inside:
                owner[i, j] = min(inside, key=lambda r: _LOOK_RANK[r.kind]).look
    walls = []
    # vertical edges at x = xs[i] between cells (i-1, j) and (i, j); horizontal ones at y = ys[j]
    for i in range(len(xs)):
        walls += _runs([(owner.get((i - 1, j)), owner.get((i, j))) for j in range(len(ys) - 1)], ys,
                       lambda a, b, x=xs[i]: [(x, a), (x, b)])
    for j in range(len(ys)):
        walls += _runs([(owner.get((i, j - 1)), owner.get((i, j))) for i in range(len(xs) - 1)], xs,
                       lambda a, b, y=ys[j]: [(a, y), (b, y)])
    return walls


def _runs(sides, coords, points) -> list[Wall]:
    """Along one grid line: `sides` [(look before, look after)] per cell step between coords[k]
    and coords[k + 1]; a wall wherever exactly one side is free, merged while the look and the
    free side stay the same. `points(a, b)`: the wall's end points from its coordinates."""
    walls, run = [], None
    for k, (before, after) in enumerate(sides):
        key = (before or after, before is None) if (before is None) != (after is None) else None
        if run is not None and key == run[0]:
            run[2] = coords[k + 1]
            continue
        if run is not None:
            walls.append(Wall(points=points(run[1], run[2]), appearance=run[0][0]))
        run = [key, coords[k], coords[k + 1]] if key is not None else None
    if run is not None:
        walls.append(Wall(points=points(run[1], run[2]), appearance=run[0][0]))
    return walls


def point_segment_distance(c, p, q) -> float:
    """Distance from point c to segment p-q."""
    px, py = q[0] - p[0], q[1] - p[1]
    L2 = px * px + py * py
    f = 0.0 if L2 == 0 else max(0.0, min(1.0, ((c[0] - p[0]) * px + (c[1] - p[1]) * py) / L2))
    return math.hypot(c[0] - p[0] - f * px, c[1] - p[1] - f * py)


def _dedupe(wp):
    out: list[tuple[float, float]] = []
    for p in wp:
        p = (round(p[0], 3), round(p[1], 3))
        if not out or math.dist(out[-1], p) > 1e-6:
            out.append(p)
    return out


def path_clearance(world: World) -> float:
    """The least distance from the walked path to a wall, box or pillar (the generator keeps it
    above CLEARANCE; the tests check it)."""
    wp = world.path.waypoints
    legs = list(zip(wp[:-1], wp[1:]))
    best = math.inf
    segs = [(w.points[k], w.points[k + 1]) for w in world.walls for k in range(len(w.points) - 1)]
    for b in world.boxes:
        hx, hy = b.size[0] / 2, b.size[1] / 2
        cs = [(b.center[0] + x, b.center[1] + y) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))]
        segs += list(zip(cs[:-1], cs[1:]))
    for p, q in legs:
        for s0, s1 in segs:
            best = min(best, _seg_seg(p, q, s0, s1))
        for c in world.cylinders:
            best = min(best, point_segment_distance(c.center, p, q) - c.radius)
    return best


def _seg_seg(p, q, a, b) -> float:
    def cross(o, s, t):
        return (s[0] - o[0]) * (t[1] - o[1]) - (s[1] - o[1]) * (t[0] - o[0])

    d1, d2, d3, d4 = cross(a, b, p), cross(a, b, q), cross(p, q, a), cross(p, q, b)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 != 0 and d3 * d4 != 0:
        return 0.0
    return min(point_segment_distance(p, a, b), point_segment_distance(q, a, b), point_segment_distance(a, p, q), point_segment_distance(b, p, q))


def _targets(rnd: random.Random, walls: list[Wall], wp, entered: list[Rect], pillars, boxes):
    """Seven to nine wall targets on walls next to the path, at least 4 m apart, and a tripod in
    up to two of the rooms and halls the path enters."""
    legs = list(zip(wp[:-1], wp[1:]))

    def near_path(c, d):
        return min(point_segment_distance(c, p, q) for p, q in legs) < d

    chosen: list[tuple[float, float, float]] = []
    cands = [w for w in walls if math.dist(*w.points) >= 1.5 and w.appearance != "door"]
    want = rnd.randint(7, 9)
    for _ in range(400):
        if len(chosen) >= want or not cands:
            break
        w = rnd.choices(cands, [math.dist(*x.points) for x in cands])[0]
        (x0, y0), (x1, y1) = w.points
        f = rnd.uniform(0.4, math.dist(*w.points) - 0.4) / math.dist(*w.points)
        c = (x0 + f * (x1 - x0), y0 + f * (y1 - y0))
        if not near_path(c, 4.0) or any(math.dist(c, t[:2]) < 4.0 for t in chosen):
            continue
        chosen.append((round(c[0], 3), round(c[1], 3), round(rnd.uniform(1.2, 1.8), 2)))
    out = [SurveyTarget(id=f"W{k + 1}", x=x, y=y, z=z) for k, (x, y, z) in enumerate(chosen)]
    tri = 0
    for r in rnd.sample(entered, len(entered)):
        if tri == 2:
            break
        for _ in range(50):
            c = (rnd.uniform(r.x0 + 0.6, r.x1 - 0.6), rnd.uniform(r.y0 + 0.6, r.y1 - 0.6))
            if near_path(c, 0.9) or any(math.dist(c, p.center) < p.radius + 0.6 for p in pillars):
                continue
            if any(abs(c[0] - b.center[0]) < b.size[0] / 2 + 0.4 and abs(c[1] - b.center[1]) < b.size[1] / 2 + 0.4
                   for b in boxes):
                continue
            tri += 1
            out.append(SurveyTarget(id=f"P{tri}", x=round(c[0], 3), y=round(c[1], 3), z=round(rnd.uniform(1.3, 1.6), 2)))
            break
    return out
