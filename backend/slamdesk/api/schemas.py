"""Pydantic schemas of the API."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class ORM(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class ProjectCreate(BaseModel):
    name: str = Field(min_length=1, max_length=200)
    description: str = ""


class ProjectOut(ORM):
    id: int
    name: str
    description: str
    created_at: datetime


class RecordingOut(ORM):
    id: int
    project_id: int
    name: str
    source_path: str
    source_format: str
    summary: dict
    created_at: datetime


class ImportRequest(BaseModel):
    path: str = Field(description="server-side path, inside the data folder")
    options: dict = Field(default_factory=dict, description="reader options, e.g. horizontal_topic")
    process: bool = Field(True, description="run the pipeline after the import")


class JobCreate(BaseModel):
    project_id: int
    recording_id: int
    stages: list[str] | None = None
    seed: int = 0


class JobOut(ORM):
    id: int
    project_id: int
    recording_id: int | None
    input_path: str | None
    stages: list
    finished_stages: list
    status: str
    stage: str | None
    fraction: float
    message: str
    error: str | None
    report: dict
    seed: int
    attempts: int
    created_by: str
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class Health(BaseModel):
    status: str
    version: str
    database: str
    data_dir: str
    worker: bool


class LoopCandidateOut(ORM):
    id: int
    recording_id: int
    node_a: int
    node_b: int
    dx: float
    dy: float
    dtheta: float
    method: str
    image_score: float | None
    match_score: float | None
    icp_fitness: float | None
    icp_rmse: float | None
    time_gap: float | None
    evidence: dict
    status: str
    decided_by: str | None
    decided_at: datetime | None
    reason: str | None


class Decision(BaseModel):
    decision: Literal["approve", "reject"]
    reason: str = Field("", max_length=2000, description="why; required to reject")
    expected_status: Literal["pending", "accepted", "rejected"] = Field(
        "pending", description="the status the reviewer saw: a candidate that changed since is a conflict")


class ObservationIn(BaseModel):
    """A click in a sub-map at map coordinates (x, y); or a position in a node's frame."""
    submap_index: int | None = None
    x: float | None = None
    y: float | None = None
    node_index: int | None = None
    x_local: float | None = None
    y_local: float | None = None


class ObservationOut(ORM):
    id: int
    node_index: int
    submap_index: int | None
    x_local: float
    y_local: float


class LandmarkCreate(BaseModel):
    name: str = Field("", max_length=200)
    observations: list[ObservationIn] = Field(min_length=1)
    surveyed: tuple[float, float, float] | None = Field(None, description="surveyed x, y, z: a control point")


class LandmarkUpdate(BaseModel):
    name: str | None = Field(None, max_length=200)
    surveyed: tuple[float, float, float] | None = None
    clear_surveyed: bool = Field(False, description="no longer a control point")
    observations: list[ObservationIn] | None = Field(None, description="replace the observations (a move)")


class LandmarkOut(ORM):
    id: int
    recording_id: int
    name: str
    kind: str
    surveyed_x: float | None
    surveyed_y: float | None
    surveyed_z: float | None
    x: float | None
    y: float | None
    deleted: bool
    created_by: str
    created_at: datetime
    observations: list[ObservationOut] = []


class GraphNodeOut(BaseModel):
    index: int
    scan_index: int
    timestamp: float
    x: float
    y: float
    theta: float
    submap_index: int | None


class GraphEdgeOut(BaseModel):
    kind: str
    node_from: int
    node_to: int
    residual: float | None
    loop_candidate_id: int | None


class ViewerFocus(BaseModel):
    recording_id: int
    candidate_id: int | None = None
    landmark_id: int | None = None


class GraphOut(BaseModel):
    recording_id: int
    version: int
    nodes: list[GraphNodeOut]
    edges: list[GraphEdgeOut]


# -- survey: targets, spans, the report ------------------------------------------------------------

class TargetCreate(BaseModel):
    name: str = Field(min_length=1, max_length=200)
    role: Literal["control", "check", "clicked"] = "clicked"
    x: float | None = Field(None, description="map x where it was clicked; without x and y it is not located yet")
    y: float | None = None
    z: float = 0.0
    surveyed: tuple[float, float, float] | None = Field(None, description="surveyed x, y, z")


class TargetUpdate(BaseModel):
    name: str | None = Field(None, min_length=1, max_length=200)
    role: Literal["control", "check", "clicked"] | None = None
    x: float | None = Field(None, description="move it: the new map x (with y)")
    y: float | None = None
    z: float | None = None
    surveyed: tuple[float, float, float] | None = None
    clear_surveyed: bool = False


class TargetOut(BaseModel):
    id: int
    name: str
    role: str
    source: str
    located: bool
    x: float | None  # in the current map
    y: float | None
    z: float | None
    node_index: int | None
    surveyed: tuple[float, float, float] | None
    created_by: str


class CsvImport(BaseModel):
    csv: str = Field(min_length=1, description="the file's text")
    role: Literal["control", "check"] = Field("check", description="targets: the role of rows that name none")
    name: str = Field("import.csv", description="the file's name, for error messages")


class SpanCreate(BaseModel):
    a: str = Field(min_length=1, description="a target's name")
    b: str = Field(min_length=1)
    name: str = Field("", max_length=200)
    reference: float | None = Field(None, gt=0, description="m; none: from the targets' surveyed coordinates")
    reference_kind: Literal["3d", "horizontal"] = "3d"
    tolerance: float = Field(0.05, gt=0)


class SpanUpdate(BaseModel):
    name: str | None = Field(None, max_length=200)
    reference: float | None = Field(None, gt=0)
    clear_reference: bool = False
    reference_kind: Literal["3d", "horizontal"] | None = None
    tolerance: float | None = Field(None, gt=0)


class SpanOut(BaseModel):
    id: int
    name: str
    target_a: str
    target_b: str
    horizontal_m: float | None
    distance_3d_m: float | None
    reference_m: float | None
    reference_source: str  # typed | surveyed | none
    reference_kind: str
    tolerance_m: float
    error_m: float | None
    error_pct: float | None
    passed: bool | None
    graph_version: int
