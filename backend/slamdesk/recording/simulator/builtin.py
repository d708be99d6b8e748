"""Built-in worlds, chosen as `builtin:NAME`, and `load_world`, which reads any world spec."""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import ValidationError

from ...errors import InputError
from .generator import generate_world
from .world import Appearance, Box, Cylinder, LightingChange, Pause, RigPath, Roof, SurveyTarget, Wall, World


def office_loop() -> World:
    """Corridors 3 m wide around a 18 x 10 m block, two rooms off them, ~300 m² walkable, like the
    paper's test scene. The rig walks the loop one and a quarter times (a loop closure)."""
    ap = {f"poster{i}": Appearance(style="posters", seed=100 + i) for i in range(12)}
    ap["door"] = Appearance(style="shopfront", seed=7, colour=(120, 80, 50), tile_size=(1.2, 2.2))
    ap["cabinet"] = Appearance(style="noise", seed=11, colour=(90, 100, 130))
    ap["pillar"] = Appearance(style="bricks", seed=12, colour=(170, 90, 70), tile_size=(1.0, 1.0))
    walls = []
    # outer walls, one appearance per stretch so that places differ; doorways (1.2 m) into two rooms
    outer: list[list[tuple[float, float]]] = [[(-3, 5), (-3, -3), (5.9, -3)], [(7.1, -3), (9, -3), (21, -3), (21, 5), (21, 8.9)],
             [(21, 10.1), (21, 13), (9, 13), (-3, 13), (-3, 5)]]
    k = 0
    for line in outer:
        for a, b in zip(line[:-1], line[1:]):
            walls.append(Wall(points=[a, b], appearance=f"poster{k % 6}"))
            k += 1
    # the inner block
    inner = [(0, 0), (9, 0), (18, 0), (18, 10), (9, 10), (0, 10), (0, 0)]
    for k, (a, b) in enumerate(zip(inner[:-1], inner[1:])):
        walls.append(Wall(points=[a, b], appearance=f"poster{6 + k}"))
    # the two rooms, with doors (the same door twice: a repeated appearance)
    walls.append(Wall(points=[(4, -3), (4, -7), (9, -7), (9, -3)], appearance="poster2"))
    walls.append(Wall(points=[(21, 7), (25, 7), (25, 12), (21, 12)], appearance="poster9"))
    walls.append(Wall(points=[(5.9, -3.0), (5.9, -3.3)], appearance="door"))
    walls.append(Wall(points=[(21.0, 8.9), (21.3, 8.9)], appearance="door"))
    return World(
        name="office-loop",
        description="Corridors around a block with a closed loop, about 300 m², like the paper's test scene",
        ceiling_height=2.8,
        appearances=ap,
        walls=walls,
        boxes=[Box(center=(2.5, -2.55), size=(1.8, 0.6, 1.2), appearance="cabinet"),
               Box(center=(19.9, 8.0), size=(0.6, 1.4, 1.8), appearance="cabinet"),
               Box(center=(6.5, -5.5), size=(1.2, 0.8, 0.75), appearance="cabinet")],
        cylinders=[Cylinder(center=(13.0, 12.5), radius=0.25, appearance="pillar"),
                   Cylinder(center=(-2.5, 6.0), radius=0.25, appearance="pillar")],
        targets=[SurveyTarget(id=f"T{i + 1}", x=x, y=y, z=z) for i, (x, y, z) in enumerate([
            (2.0, -3.0, 1.5), (15.0, -3.0, 1.5), (21.0, 2.0, 1.4), (21.0, 11.0, 1.6), (12.0, 13.0, 1.5),
            (-3.0, 9.0, 1.5), (-3.0, 1.0, 1.2), (9.0, 0.0, 1.5), (18.0, 6.0, 1.5), (4.0, 10.0, 1.5)])],
        path=RigPath(
            waypoints=[(-1.5, -1.5), (6.5, -1.5), (6.5, -5.0), (6.5, -1.5), (19.5, -1.5), (19.5, 9.5), (23.0, 9.5),
                       (19.5, 9.5), (19.5, 11.5), (-1.5, 11.5), (-1.5, -1.5), (10.0, -1.5)],
            speed=1.4, pauses=[Pause(waypoint=0, seconds=2.0), Pause(waypoint=10, seconds=1.0)]),
    )


def walking_street() -> World:
    """A street of identical shop fronts between two blocks, an arcade under a roof, a long
    plain corridor, and a dark dead-end spur walked out and back: the hard cases of real
    buildings (repeated appearance, sliding matches, a stretch only landmarks can fix,
    lighting that changes between passes). About 3,000 m² walkable."""
    ap = {
        "shop": Appearance(style="shopfront", seed=21, colour=(60, 90, 140), tile_size=(6.0, 3.5)),
        "brick": Appearance(style="bricks", seed=22, colour=(150, 80, 60), tile_size=(2.0, 2.0)),
        "plain": Appearance(style="plain", seed=23, colour=(205, 205, 200)),
        "dark": Appearance(style="plain", seed=24, colour=(40, 40, 45)),
        "poster": Appearance(style="posters", seed=25),
        "poster2": Appearance(style="posters", seed=26),
        "road": Appearance(style="noise", seed=27, colour=(90, 90, 95), tile_size=(3.0, 3.0)),
        "roof": Appearance(style="tiles", seed=28, colour=(200, 200, 190), tile_size=(2.0, 2.0)),
        "pillar": Appearance(style="bricks", seed=29, colour=(120, 120, 120), tile_size=(1.0, 1.0)),
    }
    walls = []
    # block A (south of the street) and block B (north): shop fronts 12 m wide facing the street,
    # each with a recessed doorway (2 m wide, 1 m deep), the same front over and over
    def shop(x0, y, depth):
        return Wall(points=[(x0, y), (x0 + 4, y), (x0 + 4, y + depth), (x0 + 6, y + depth), (x0 + 6, y),
                            (x0 + 12, y)], height=6.0, appearance="shop")

    for x0 in range(0, 60, 12):
        walls.append(shop(x0, 0, -1.0))
        if x0 == 24:  # the corridor's entrance
            walls.append(Wall(points=[(24, 10), (29, 10)], height=6.0, appearance="shop"))
            walls.append(Wall(points=[(31, 10), (36, 10)], height=6.0, appearance="shop"))
        else:
            walls.append(shop(x0, 10, 1.0))
    # the outer ring: alleys 6 m wide around both blocks
    walls.append(Wall(points=[(-6, -31), (66, -31), (66, 2)], height=6.0, appearance="poster"))
    walls.append(Wall(points=[(66, 8), (66, 36), (-6, 36), (-6, -31)], height=6.0, appearance="poster"))
    # the arcade: a roofed stretch of the west alley, with pillars
    cyl = [Cylinder(center=(-4.8, float(y)), radius=0.3, height=4.0, appearance="pillar") for y in range(-20, 31, 10)]
    # lamp posts along the street, staggered, and bollards along the alleys: what a street has
    cyl += [Cylinder(center=(float(x), 1.2 if (x // 8) % 2 else 8.8), radius=0.12, height=4.5, appearance="pillar")
            for x in range(4, 60, 8)]
    cyl += [Cylinder(center=(float(x), y), radius=0.2, height=1.2, appearance="pillar")
            for x in range(5, 60, 10) for y in (-30.2, 35.2)]
    cyl += [Cylinder(center=(x, float(y)), radius=0.2, height=1.2, appearance="pillar")
            for y in range(-25, 35, 10) for x in (65.2,) if y != 5]
    # a long plain corridor (symmetric, featureless) cut through block B, and a dark dead end
    walls.append(Wall(points=[(29, 10), (29, 27)], height=3.0, appearance="plain"))
    walls.append(Wall(points=[(31, 10), (31, 27)], height=3.0, appearance="plain"))
    walls.append(Wall(points=[(29, 27), (31, 27)], height=3.0, appearance="poster2"))
    walls.append(Wall(points=[(66, 2), (80, 2), (80, 8), (66, 8)], height=3.0, appearance="dark"))
    return World(
        name="walking-street",
        description="Mixed indoor/outdoor street scene with several loops over thousands of m²",
        ceiling_height=None,
        floor_appearance="road",
        appearances=ap,
        walls=walls,
        cylinders=cyl,
        roofs=[Roof(center=(-3.0, 2.5), size=(6.0, 67.0), z=4.0, appearance="roof"),
               Roof(center=(30.0, 18.5), size=(2.0, 17.0), z=3.0, appearance="roof"),
               Roof(center=(73.0, 5.0), size=(14.0, 6.0), z=3.0, appearance="roof")],
        boxes=[Box(center=(20.0, 2.0), size=(2.0, 1.0, 1.0), appearance="poster2"),
               Box(center=(45.0, 8.0), size=(1.5, 1.5, 1.0), appearance="poster")],
        targets=[SurveyTarget(id=f"S{i + 1}", x=x, y=y, z=z) for i, (x, y, z) in enumerate([
            (10.0, 0.0, 1.5), (50.0, 10.0, 1.5), (60.0, -10.0, 1.5), (0.0, -12.0, 1.5), (-6.0, 20.0, 1.5),
            (66.0, 20.0, 1.5), (29.0, 20.0, 1.5), (80.0, 5.0, 1.2), (30.0, -31.0, 1.5), (30.0, 36.0, 1.5)])],
        path=RigPath(
            waypoints=[(2, 5), (58, 5), (63, 5), (63, -28), (-3, -28), (-3, 5), (2, 5), (30, 5), (30, 25), (30, 5),
                       (58, 5), (63, 5), (77, 5), (63, 5), (63, 33), (-3, 33), (-3, 5), (20, 5)],
            speed=1.4, pauses=[Pause(waypoint=0, seconds=2.0), Pause(waypoint=8, seconds=2.0)]),
        lighting=[LightingChange(after_s=0.0, brightness=1.0), LightingChange(after_s=150.0, brightness=0.65),
                  LightingChange(after_s=260.0, brightness=1.2)],
    )


BUILTIN = {"office-loop": office_loop, "walking-street": walking_street}


def load_world(spec: str, seed: int = 0) -> tuple[World, Path | None]:
    """`builtin:NAME`, `builtin:random` (the building drawn from `seed`), `builtin:random:N`, or
    a JSON file. Returns the world and the folder image paths are relative to."""
    if spec.startswith("builtin:"):
        name = spec.split(":", 1)[1]
        if name == "random" or name.startswith("random:"):
            n = name.split(":", 1)[1] if ":" in name else str(seed)
            if not n.lstrip("-").isdigit():
                raise InputError(spec, f"expected builtin:random:N with N a whole number, got {n!r}")
            return generate_world(int(n)), None
        if name not in BUILTIN:
            raise InputError(spec, f"no built-in world {name!r}; there are: "
                             f"{', '.join(sorted(BUILTIN))}, random (a generated building: --seed N)")
        return BUILTIN[name](), None
    path = Path(spec)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise InputError(path, f"cannot be read: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise InputError(path, f"is not valid JSON: {e.msg}", line=e.lineno) from None
    try:
        return World.model_validate(data), path.parent
    except ValidationError as e:
        err = e.errors()[0]
        raise InputError(path, err["msg"], field=".".join(str(x) for x in err["loc"]) or None) from None
