"""Pydantic schemas of the API."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pathlib import PurePath

from pydantic import BaseModel, ConfigDict, Field, field_validator

# ids in paths and bodies: SQLite and PostgreSQL integers are 64-bit
MAX_ID = 2**63 - 1


class Out(BaseModel):
    """A response: a field with a default is always in it, so the schema marks it required (the
    dashboard's generated types need not test for it)."""
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class ORM(Out):
    model_config = ConfigDict(from_attributes=True, json_schema_serialization_defaults_required=True)


class Body(BaseModel):
    """A request body: NaN and Infinity are refused (json accepts them, no map coordinate is
    one), unknown fields too (a typo is an error, not a silent default)."""
    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class ProjectCreate(Body):
    name: str = Field(min_length=1, max_length=200)
    description: str = Field("", max_length=5000)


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


class ImportOptions(Body):
    """What a client may tell the readers (nothing that names a server folder)."""
    horizontal_topic: str | None = Field(None, max_length=200, description="a bag's horizontal laser topic")
    vertical_topic: str | None = Field(None, max_length=200, description="a bag's vertical laser topic")
    laser: Literal["FLASER", "RLASER", "ROBOTLASER1"] | None = Field(None, description="a CARMEN log's laser")
    line_odometry: bool | None = Field(None, description="a CARMEN log without ODOM lines: the robot pose of each "
                                       "laser line is its odometry")


class ImportRequest(Body):
    path: str = Field(max_length=1000, description="server-side path, inside incoming/ of the data folder")
    options: ImportOptions = Field(default_factory=ImportOptions, description="reader options")
    process: bool = Field(True, description="run the pipeline after the import")


class JobCreate(Body):
    project_id: int = Field(ge=1, le=MAX_ID)
    recording_id: int = Field(ge=1, le=MAX_ID)
    stages: list[str] | None = Field(None, max_length=20)
    seed: int = Field(0, ge=0, le=2**32 - 1)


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
    preview_at: datetime | None = Field(None, description="when the map so far (GET /api/jobs/{id}/preview.png) "
                                        "was last drawn; none when the job runs no slam stage now")

    @field_validator("input_path")
    @classmethod
    def _no_server_paths(cls, v: str | None) -> str | None:
        """Paths inside the data folder are kept relative; any other shows only its name."""
        return PurePath(v).name if v and PurePath(v).is_absolute() else v


class Health(Out):
    status: str
    version: str
    database: str
    worker: bool


class WorkerOut(Out):
    """A job worker: alive while its heartbeat is fresh; the job it runs now, if any."""
    name: str
    kind: str
    host: str
    started_at: datetime
    seen_at: datetime
    alive: bool
    job_id: int | None = None
    stage: str | None = None
    fraction: float | None = None


class LoginRequest(Body):
    name: str = Field(min_length=1, max_length=100)
    password: str = Field(min_length=1, max_length=1000)


class Me(Out):
    name: str
    role: str
    mode: str = Field(description="session (signed in), token (API token) or local (no users, loopback)")


class UserCreate(Body):
    name: str = Field(min_length=1, max_length=100)
    role: Literal["viewer", "reviewer", "admin"]
    password: str | None = Field(None, min_length=8, max_length=1000)


class UserOut(ORM):
    name: str
    role: str
    disabled: bool
    created_at: datetime


class UserCreated(Out):
    name: str
    role: str
    token: str = Field(description="the user's API token: shown only now")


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
    status: Literal["pending", "accepted", "rejected"]
    decided_by: str | None
    decided_at: datetime | None
    reason: str | None


class Decision(Body):
    decision: Literal["approve", "reject"]
    reason: str = Field("", max_length=2000, description="why; required to reject")
    expected_status: Literal["pending", "accepted", "rejected"] = Field(
        "pending", description="the status the reviewer saw: a candidate that changed since is a conflict")


class WeakStretchOut(Out):
    """A stretch of the trajectory the scans did not fix: a review item."""

    id: int
    recording_id: int
    first_scan: int
    last_scan: int
    reasons: list[str]
    explanation: list[str] = Field(description="each reason in words")
    length_m: float
    direction_deg: float | None = Field(description="the axis (mod 180, map frame) the scans left unfixed")
    information: float | None
    failed_fraction: float
    spread_m: float
    status: Literal["open", "checked"]
    decided_by: str | None
    decided_at: datetime | None
    note: str | None
    advice: str
    path: list[list[float]] = Field(description="the rig's path through it in the current map, [x, y] in m")


class StretchDecision(Body):
    status: Literal["checked", "open"] = Field(description="checked: tied down or found harmless; open: again")
    note: str = Field("", max_length=2000)
    expected_status: Literal["checked", "open"] = Field("open", description="the status the reviewer saw")


class UndoOut(Out):
    """What an undo would take back now: the person's newest edit on the recording (none: nothing,
    or an import stands in the way)."""
    event_id: int | None = None
    label: str | None = None


class UndoRequest(Body):
    expected_event_id: int | None = Field(None, ge=1, le=MAX_ID,
                                          description="the edit the undo button showed: another is a 409")


class UndoDone(Out):
    undone: str
    next: UndoOut


class ObservationIn(Body):
    """A click in a sub-map at map coordinates (x, y); or a position in a node's frame."""
    submap_index: int | None = Field(None, ge=0, le=MAX_ID)
    x: float | None = None
    y: float | None = None
    node_index: int | None = Field(None, ge=0, le=MAX_ID)
    x_local: float | None = None
    y_local: float | None = None


class ObservationOut(ORM):
    id: int
    node_index: int
    submap_index: int | None
    x_local: float
    y_local: float


class LandmarkCreate(Body):
    name: str = Field("", max_length=200)
    observations: list[ObservationIn] = Field(min_length=1, max_length=100)
    surveyed: tuple[float, float, float] | None = Field(None, description="surveyed x, y, z: a control point")


class LandmarkUpdate(Body):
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


class GraphNodeOut(Out):
    index: int
    scan_index: int
    timestamp: float
    x: float
    y: float
    theta: float
    submap_index: int | None


class GraphEdgeOut(Out):
    kind: str
    node_from: int
    node_to: int
    residual: float | None
    loop_candidate_id: int | None


class ViewerFocus(Body):
    recording_id: int = Field(ge=1, le=MAX_ID)
    candidate_id: int | None = Field(None, ge=1, le=MAX_ID)
    landmark_id: int | None = Field(None, ge=1, le=MAX_ID)


class ViewerAddress(Out):
    url: str | None = Field(description="where the 3D viewer listens; None: this server runs none")


class ViewerFocusOut(Out):
    recording_id: int
    candidate_id: int | None
    landmark_id: int | None
    at: tuple[float, float] | None = Field(description="the map point the viewer's cameras look at")


class MapGeometry(Out):
    """Where map.png lies in the map frame."""
    origin: tuple[float, float] = Field(description="its lower-left corner (m)")
    resolution: float = Field(description="metres per pixel")
    width: int
    height: int


class SubmapOut(Out):
    """A sub-map's image geometry: pixel (col, row) of its PNG is at map x = origin_x +
    (col + 0.5) resolution, y = origin_y + (height - row - 0.5) resolution."""
    index: int
    first_scan: int
    last_scan: int
    anchor_node: int | None
    version: int
    resolution: float
    origin: tuple[float, float]
    width: int
    height: int


class GraphChangeOut(Out):
    """How far the trajectory moved between two graph versions."""
    recording_id: int
    before_version: int
    after_version: int
    scans: int
    mean_m: float
    p95_m: float
    max_m: float
    max_at: tuple[float, float] | None = Field(None, description="where it moved most, after")
    max_before: tuple[float, float] | None = Field(None, description="that place before")
    max_time: float | None = None
    max_rotation_deg: float


class GraphOut(Out):
    recording_id: int
    version: int
    nodes: list[GraphNodeOut]
    edges: list[GraphEdgeOut]


# -- survey: targets, spans, the report ------------------------------------------------------------

class TargetCreate(Body):
    name: str = Field(min_length=1, max_length=200)
    role: Literal["control", "check", "clicked"] = "clicked"
    x: float | None = Field(None, description="map x where it was clicked; without x and y it is not located yet")
    y: float | None = None
    z: float = 0.0
    surveyed: tuple[float, float, float] | None = Field(None, description="surveyed x, y, z")


class TargetUpdate(Body):
    name: str | None = Field(None, min_length=1, max_length=200)
    role: Literal["control", "check", "clicked"] | None = None
    x: float | None = Field(None, description="move it: the new map x (with y)")
    y: float | None = None
    z: float | None = None
    surveyed: tuple[float, float, float] | None = None
    clear_surveyed: bool = False


class TargetOut(Out):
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


class CsvImport(Body):
    csv: str = Field(min_length=1, max_length=5_000_000, description="the file's text")
    role: Literal["control", "check"] = Field("check", description="targets: the role of rows that name none")
    name: str = Field("import.csv", max_length=200, description="the file's name, for error messages")


class SpanCreate(Body):
    a: str = Field(min_length=1, max_length=200, description="a target's name")
    b: str = Field(min_length=1, max_length=200)
    name: str = Field("", max_length=200)
    reference: float | None = Field(None, gt=0, description="m; none: from the targets' surveyed coordinates")
    reference_kind: Literal["3d", "horizontal"] = "3d"
    tolerance: float = Field(0.05, gt=0)


class SpanUpdate(Body):
    name: str | None = Field(None, max_length=200)
    reference: float | None = Field(None, gt=0)
    clear_reference: bool = False
    reference_kind: Literal["3d", "horizontal"] | None = None
    tolerance: float | None = Field(None, gt=0)


class SpanOut(Out):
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
    weak_stretches: list[int] = Field(default_factory=list, description="the open weak stretches the span crosses")
    verified_by_map: bool | None = Field(None, description="False: the span crosses a weak stretch")
