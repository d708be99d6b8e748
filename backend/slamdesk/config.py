"""The one configuration model. Every run records the config it used (job.config, report.json)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import InputError


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SlamConfig(_Section):
    method: str = Field("odometry-passthrough", description="odometry-passthrough until the particle filter lands")
    node_min_translation: float = Field(0.25, gt=0, description="new keyframe node after this many metres")
    node_min_rotation_deg: float = Field(10.0, gt=0, description="... or after this many degrees of turn")
    # Odometry edge covariance: sigma = base + factor * |motion|, per axis.
    odom_sigma_xy_base: float = 0.02
    odom_sigma_xy_per_m: float = 0.05
    odom_sigma_theta_base_deg: float = 0.5
    odom_sigma_theta_per_rad: float = 0.05


class MapConfig(_Section):
    resolution: float = Field(0.05, gt=0, description="cell size in metres")
    grid_size: int = Field(65536, gt=0, description="N of the global N x N cell index space")
    tile_size: int = Field(64, gt=0, description="n of the n x n tiles")
    submap_length_m: float = Field(25.0, gt=0, description="trajectory length covered by one sub-map")
    max_free_range: float = Field(30.0, gt=0, description="free space is marked along a beam up to this range")
    occupied_threshold: float = 0.65
    free_threshold: float = 0.2


class PipelineConfig(_Section):
    slam: SlamConfig = SlamConfig()
    map: MapConfig = MapConfig()


def load_config(path: str | Path | None) -> PipelineConfig:
    """Read a JSON or TOML config file; missing keys take their defaults."""
    if path is None:
        return PipelineConfig()
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(path, f"cannot be read: {e.strerror}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"is not valid JSON: {e.msg}", line=e.lineno) from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, f"is not valid TOML: {e}") from None
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        raise InputError(path, err["msg"], field=".".join(str(x) for x in err["loc"])) from None
