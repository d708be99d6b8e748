"""The world file: a pydantic model (its JSON schema documents the format; docs/world-format.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

XY = tuple[float, float]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Appearance(_M):
    """How a surface looks: a procedural texture (style + seed) or an image file."""

    kind: Literal["procedural", "image"] = "procedural"
    style: Literal["posters", "plain", "bricks", "noise", "shopfront", "tiles"] = "posters"
    seed: int = 0
    colour: tuple[int, int, int] = (190, 190, 185)  # base RGB
    image: str | None = Field(None, description="image file (kind=image), relative to the world file")
    tile_size: XY = Field((2.0, 2.0), description="metres of surface one texture repeat covers (u, v)")

    @model_validator(mode="after")
    def _image_needs_path(self):
        if self.kind == "image" and not self.image:
            raise ValueError("an image appearance needs 'image'")
        return self


class Wall(_M):
    points: list[XY] = Field(min_length=2, description="a polyline in the floor plane, metres")
    height: float | None = Field(None, gt=0, description="default: the ceiling height (3 m outdoors)")
    appearance: str = "wall"
    closed: bool = False


class Box(_M):
    center: XY
    size: tuple[float, float, float] = Field(description="x, y, z extent in metres")
    yaw_deg: float = 0.0
    appearance: str = "furniture"


class Cylinder(_M):
    center: XY
    radius: float = Field(gt=0)
    height: float | None = Field(None, gt=0)
    appearance: str = "pillar"


class Roof(_M):
    """A horizontal surface seen from below (a roof over part of an outdoor scene)."""

    center: XY
    size: XY
    z: float = Field(gt=0)
    yaw_deg: float = 0.0
    appearance: str = "ceiling"


class SurveyTarget(_M):
    id: str
    x: float
    y: float
    z: float


class Pause(_M):
    waypoint: int = Field(ge=0)
    seconds: float = Field(gt=0)


class RigPath(_M):
    waypoints: list[XY] = Field(min_length=2)
    speed: float = Field(1.0, gt=0, le=3.0, description="m/s, at most 3")
    pauses: list[Pause] = []


class LightingChange(_M):
    after_s: float = Field(ge=0)
    brightness: float = Field(gt=0, description="multiplies every colour from this time on")


class LidarModel(_M):
    fov_deg: float = Field(270.0, gt=0, le=360)
    beams: int = Field(1081, ge=2)
    rate_hz: float = Field(30.0, gt=0)
    range_min: float = 0.1
    range_max: float = 30.0
    range_noise: float = Field(0.03, ge=0, description="std of the range noise, m")
    dropout: float = Field(0.002, ge=0, le=1, description="probability that a beam returns nothing")


class CameraRig(_M):
    width: int = Field(1024, ge=16)
    height: int = Field(512, ge=8)
    rate_hz: float = Field(5.0, gt=0)
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 1.7)
    noise: float = Field(2.0, ge=0, description="std of the pixel noise, grey levels")


class PinholeRig(_M):
    """An optional front-facing pinhole camera (OpenCV model, optical axis along the base's x)."""

    width: int = Field(640, ge=16)
    height: int = Field(480, ge=16)
    fov_deg: float = Field(90.0, gt=10, lt=170, description="horizontal field of view")
    distortion: tuple[float, float, float, float, float] = Field((-0.05, 0.01, 0.0, 0.0, 0.0),
                                                               description="OpenCV k1 k2 p1 p2 k3")
    rate_hz: float = Field(5.0, gt=0)
    mount_xyz: tuple[float, float, float] = (0.1, 0.0, 1.6)
    noise: float = Field(2.0, ge=0)


class Rig(_M):
    horizontal: LidarModel = LidarModel()
    horizontal_mount_xyz: tuple[float, float, float] = (0.15, 0.0, 1.0)
    vertical: LidarModel | None = LidarModel(range_noise=0.01)
    vertical_mount_xyz: tuple[float, float, float] = (-0.1, 0.0, 1.3)
    camera: CameraRig | None = CameraRig()
    front_camera: PinholeRig | None = Field(None, description="optional pinhole front view (none by default)")
    odometry: bool = Field(False, description="simulate wheel odometry (the paper's rig has none)")
    odometry_noise: tuple[float, float] = Field((0.02, 0.01), description="std per metre, std rad per rad")
    odometry_drift_deg_per_m: float = 0.3
    timestamp_jitter_s: float = 0.0005
    start_time: float = 1_700_000_000.0


class World(_M):
    name: str
    description: str = ""
    ceiling_height: float | None = Field(3.0, description="metres; null outdoors (sky)")
    floor_appearance: str = "floor"
    ceiling_appearance: str = "ceiling"
    sky_colour: tuple[int, int, int] = (150, 180, 220)
    appearances: dict[str, Appearance] = {}
    walls: list[Wall] = []
    boxes: list[Box] = []
    cylinders: list[Cylinder] = []
    roofs: list[Roof] = []
    targets: list[SurveyTarget] = []
    path: RigPath
    lighting: list[LightingChange] = []
    rig: Rig = Rig()

    @model_validator(mode="after")
    def _appearances_exist(self):
        names = set(self.appearances) | {"wall", "furniture", "pillar", "floor", "ceiling"}
        used = [w.appearance for w in self.walls] + [b.appearance for b in self.boxes] + \
               [c.appearance for c in self.cylinders] + [r.appearance for r in self.roofs] + [self.floor_appearance, self.ceiling_appearance]
        missing = sorted(set(used) - names)
        if missing:
            raise ValueError(f"appearance {missing[0]!r} is used but not defined in 'appearances'")
        for p in self.path.pauses:
            if p.waypoint >= len(self.path.waypoints):
                raise ValueError(f"a pause refers to waypoint {p.waypoint}, the path has {len(self.path.waypoints)}")
        return self

    def appearance(self, name: str) -> Appearance:
        defaults = {"wall": Appearance(style="posters", seed=1), "furniture": Appearance(style="noise", seed=2,
                    colour=(140, 110, 80)), "pillar": Appearance(style="bricks", seed=3),
                    "floor": Appearance(style="tiles", seed=4, colour=(120, 120, 125), tile_size=(1.0, 1.0)),
                    "ceiling": Appearance(style="plain", seed=5, colour=(230, 230, 228))}
        return self.appearances.get(name) or defaults[name]
