"""SQLAlchemy 2 models: the project store. Schema changes go through Alembic (migrations/)."""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class Base(DeclarativeBase):
    pass


class Project(Base):
    __tablename__ = "project"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    recordings: Mapped[list["Recording"]] = relationship(back_populates="project", cascade="all, delete-orphan")


class Recording(Base):
    __tablename__ = "recording"
    id: Mapped[int] = mapped_column(primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("project.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    source_path: Mapped[str] = mapped_column(Text)
    source_format: Mapped[str] = mapped_column(String(40))
    folder: Mapped[str] = mapped_column(Text)  # native recording folder, relative to the data folder
    summary: Mapped[dict] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    project: Mapped[Project] = relationship(back_populates="recordings")


class Job(Base):
    __tablename__ = "job"
    id: Mapped[int] = mapped_column(primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("project.id", ondelete="CASCADE"), index=True)
    recording_id: Mapped[int | None] = mapped_column(ForeignKey("recording.id", ondelete="SET NULL"))
    input_path: Mapped[str | None] = mapped_column(Text)
    input_options: Mapped[dict] = mapped_column(JSON, default=dict)
    stages: Mapped[list] = mapped_column(JSON)  # stage names, in order
    finished_stages: Mapped[list] = mapped_column(JSON, default=list)
    status: Mapped[str] = mapped_column(String(20), default="queued", index=True)
    stage: Mapped[str | None] = mapped_column(String(40))
    fraction: Mapped[float] = mapped_column(Float, default=0.0)  # of the current stage
    message: Mapped[str] = mapped_column(Text, default="")
    error: Mapped[str | None] = mapped_column(Text)
    config: Mapped[dict] = mapped_column(JSON, default=dict)
    seed: Mapped[int] = mapped_column(Integer, default=0)
    report: Mapped[dict] = mapped_column(JSON, default=dict)  # seconds per stage, counts
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker: Mapped[str | None] = mapped_column(String(100))
    created_by: Mapped[str] = mapped_column(String(100), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    preview_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))  # the map so far, written then


class JobPreview(Base):
    """The map a running slam stage has made so far (its best particle's map and path), as an
    image, replaced every few seconds and removed when the job ends: the operator sees a
    problem before the job finishes, on whichever machine it runs."""

    __tablename__ = "job_preview"
    job_id: Mapped[int] = mapped_column(ForeignKey("job.id", ondelete="CASCADE"), primary_key=True)
    png: Mapped[bytes] = mapped_column(LargeBinary)
    scans: Mapped[int] = mapped_column(Integer)  # of the recording's, mapped so far
    total: Mapped[int] = mapped_column(Integer)
    phase: Mapped[str] = mapped_column(String(40), default="")  # LiDAR odometry, particle filter
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Trajectory(Base):
    """A pose for every horizontal scan: from odometry, SLAM, or an optimisation."""

    __tablename__ = "trajectory"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(20))  # slam | optimised
    method: Mapped[str] = mapped_column(String(60))  # e.g. odometry-passthrough, rbpf
    version: Mapped[int] = mapped_column(Integer, default=0)  # graph version it belongs to
    timestamps: Mapped[bytes] = mapped_column(LargeBinary)
    poses: Mapped[bytes] = mapped_column(LargeBinary)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Submap(Base):
    __tablename__ = "submap"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    first_scan: Mapped[int] = mapped_column(Integer)
    last_scan: Mapped[int] = mapped_column(Integer)
    anchor_node: Mapped[int | None] = mapped_column(Integer)  # node index
    resolution: Mapped[float] = mapped_column(Float)
    grid_size: Mapped[int] = mapped_column(Integer)  # N of the global N x N index space
    tile_size: Mapped[int] = mapped_column(Integer)  # n of the n x n tiles
    bounds: Mapped[list] = mapped_column(JSON)  # [i_min, j_min, i_max, j_max] in cells, inclusive
    version: Mapped[int] = mapped_column(Integer, default=0)
    tiles: Mapped[list["SubmapTile"]] = relationship(cascade="all, delete-orphan")
    __table_args__ = (UniqueConstraint("recording_id", "index", name="uq_submap_index"),)


class SubmapTile(Base):
    __tablename__ = "submap_tile"
    id: Mapped[int] = mapped_column(primary_key=True)
    submap_id: Mapped[int] = mapped_column(ForeignKey("submap.id", ondelete="CASCADE"), index=True)
    ti: Mapped[int] = mapped_column(Integer)
    tj: Mapped[int] = mapped_column(Integer)
    hits: Mapped[bytes] = mapped_column(LargeBinary)
    misses: Mapped[bytes] = mapped_column(LargeBinary)


class Node(Base):
    """A keyframe of the pose graph."""

    __tablename__ = "node"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    scan_index: Mapped[int] = mapped_column(Integer)
    timestamp: Mapped[float] = mapped_column(Float)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    theta: Mapped[float] = mapped_column(Float)
    submap_index: Mapped[int | None] = mapped_column(Integer)
    __table_args__ = (UniqueConstraint("recording_id", "index", name="uq_node_index"),)


class Edge(Base):
    __tablename__ = "edge"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(20))  # odometry | loop
    node_from: Mapped[int] = mapped_column(Integer)  # node index
    node_to: Mapped[int] = mapped_column(Integer)
    dx: Mapped[float] = mapped_column(Float)
    dy: Mapped[float] = mapped_column(Float)
    dtheta: Mapped[float] = mapped_column(Float)
    information: Mapped[list] = mapped_column(JSON)  # 3x3
    residual: Mapped[float | None] = mapped_column(Float)
    loop_candidate_id: Mapped[int | None] = mapped_column(ForeignKey("loop_candidate.id", ondelete="SET NULL"))


class LoopCandidate(Base):
    __tablename__ = "loop_candidate"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    node_a: Mapped[int] = mapped_column(Integer)
    node_b: Mapped[int] = mapped_column(Integer)
    dx: Mapped[float] = mapped_column(Float)
    dy: Mapped[float] = mapped_column(Float)
    dtheta: Mapped[float] = mapped_column(Float)
    information: Mapped[list] = mapped_column(JSON)
    method: Mapped[str] = mapped_column(String(20))  # visual | lidar | manual
    image_score: Mapped[float | None] = mapped_column(Float)
    match_score: Mapped[float | None] = mapped_column(Float)
    icp_fitness: Mapped[float | None] = mapped_column(Float)
    icp_rmse: Mapped[float | None] = mapped_column(Float)
    time_gap: Mapped[float | None] = mapped_column(Float)
    evidence: Mapped[dict] = mapped_column(JSON, default=dict)
    status: Mapped[str] = mapped_column(String(20), default="pending", index=True)
    decided_by: Mapped[str | None] = mapped_column(String(100))
    decided_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    reason: Mapped[str | None] = mapped_column(Text)


class WeakStretch(Base):
    """A stretch of the trajectory the scans did not fix (slam/uncertainty.py), by scan index:
    it outlives re-optimisations and is drawn at the current trajectory's poses. A reviewer
    marks it checked once it is tied down (a landmark, a control point) or found harmless."""

    __tablename__ = "weak_stretch"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    first_scan: Mapped[int] = mapped_column(Integer)
    last_scan: Mapped[int] = mapped_column(Integer)
    reasons: Mapped[list] = mapped_column(JSON)
    length_m: Mapped[float] = mapped_column(Float)
    direction_deg: Mapped[float | None] = mapped_column(Float)
    information: Mapped[float | None] = mapped_column(Float)
    failed_fraction: Mapped[float] = mapped_column(Float, default=0.0)
    spread_m: Mapped[float] = mapped_column(Float, default=0.0)
    status: Mapped[str] = mapped_column(String(20), default="open")  # open | checked
    decided_by: Mapped[str | None] = mapped_column(String(100))
    decided_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    note: Mapped[str | None] = mapped_column(Text)


class Landmark(Base):
    __tablename__ = "landmark"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    kind: Mapped[str] = mapped_column(String(20), default="virtual")  # virtual | control
    surveyed_x: Mapped[float | None] = mapped_column(Float)
    surveyed_y: Mapped[float | None] = mapped_column(Float)
    surveyed_z: Mapped[float | None] = mapped_column(Float)
    x: Mapped[float | None] = mapped_column(Float)  # current estimate in the map frame
    y: Mapped[float | None] = mapped_column(Float)
    deleted: Mapped[bool] = mapped_column(Boolean, default=False)
    created_by: Mapped[str] = mapped_column(String(100), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    observations: Mapped[list["Observation"]] = relationship(cascade="all, delete-orphan")


class Observation(Base):
    __tablename__ = "observation"
    id: Mapped[int] = mapped_column(primary_key=True)
    landmark_id: Mapped[int] = mapped_column(ForeignKey("landmark.id", ondelete="CASCADE"), index=True)
    node_index: Mapped[int] = mapped_column(Integer)
    submap_index: Mapped[int | None] = mapped_column(Integer)
    x_local: Mapped[float] = mapped_column(Float)  # in the node's frame
    y_local: Mapped[float] = mapped_column(Float)


class Cloud(Base):
    __tablename__ = "cloud"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    path: Mapped[str] = mapped_column(Text)  # relative to the data folder
    num_points: Mapped[int] = mapped_column(Integer)
    graph_version: Mapped[int] = mapped_column(Integer, default=0)
    summary: Mapped[dict] = mapped_column(JSON, default=dict)  # counts, bounds, how it was built
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Target(Base):
    """A named point: in the map (anchored to the nearest node, so it follows the map when the
    graph is re-optimised), with surveyed coordinates where it was surveyed. A control point's
    surveyed coordinates enter the optimisation; a check point's never do (it validates)."""

    __tablename__ = "target"
    id: Mapped[int] = mapped_column(primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("project.id", ondelete="CASCADE"), index=True)
    recording_id: Mapped[int | None] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    x: Mapped[float] = mapped_column(Float)  # map position when last located / computed
    y: Mapped[float] = mapped_column(Float)
    z: Mapped[float] = mapped_column(Float, default=0.0)
    role: Mapped[str] = mapped_column(String(20), default="clicked")  # control | check | clicked
    source: Mapped[str] = mapped_column(String(40), default="")
    node_index: Mapped[int | None] = mapped_column(Integer)  # the anchor; None: not located in the map
    x_local: Mapped[float | None] = mapped_column(Float)  # in the anchor node's frame
    y_local: Mapped[float | None] = mapped_column(Float)
    surveyed_x: Mapped[float | None] = mapped_column(Float)
    surveyed_y: Mapped[float | None] = mapped_column(Float)
    surveyed_z: Mapped[float | None] = mapped_column(Float)
    created_by: Mapped[str] = mapped_column(String(100), default="")
    __table_args__ = (UniqueConstraint("project_id", "name", name="uq_target_name"),)


class Measurement(Base):
    """A span between two targets, with its reference distance (a total station's) if known."""

    __tablename__ = "measurement"
    id: Mapped[int] = mapped_column(primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("project.id", ondelete="CASCADE"), index=True)
    recording_id: Mapped[int | None] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    target_a: Mapped[int] = mapped_column(ForeignKey("target.id", ondelete="CASCADE"))
    target_b: Mapped[int] = mapped_column(ForeignKey("target.id", ondelete="CASCADE"))
    reference_distance: Mapped[float | None] = mapped_column(Float)
    reference_kind: Mapped[str] = mapped_column(String(20), default="3d")  # 3d | horizontal
    tolerance: Mapped[float] = mapped_column(Float, default=0.05)
    horizontal_distance: Mapped[float | None] = mapped_column(Float)  # at graph_version
    distance_3d: Mapped[float | None] = mapped_column(Float)
    graph_version: Mapped[int] = mapped_column(Integer, default=0)
    created_by: Mapped[str] = mapped_column(String(100), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Event(Base):
    """Who did what, when: every decision and every job transition."""

    __tablename__ = "event"
    id: Mapped[int] = mapped_column(primary_key=True)
    project_id: Mapped[int | None] = mapped_column(ForeignKey("project.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    actor: Mapped[str] = mapped_column(String(100))
    action: Mapped[str] = mapped_column(String(60))
    entity: Mapped[str] = mapped_column(String(40))
    entity_id: Mapped[int | None] = mapped_column(Integer)
    details: Mapped[dict] = mapped_column(JSON, default=dict)


Index("ix_event_entity", Event.entity, Event.entity_id)


class User(Base):
    """Someone who signs in: a role (viewer < reviewer < admin), a password hash (argon2) for
    the dashboard's login, API tokens for scripts."""

    __tablename__ = "app_user"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    role: Mapped[str] = mapped_column(String(20))
    password_hash: Mapped[str | None] = mapped_column(Text)
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class ApiToken(Base):
    """A bearer token; only its SHA-256 is kept (the token itself is shown once)."""

    __tablename__ = "api_token"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("app_user.id", ondelete="CASCADE"), index=True)
    digest: Mapped[str] = mapped_column(String(64), unique=True)
    label: Mapped[str] = mapped_column(String(100), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    last_used_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class LoginSession(Base):
    """A signed-in browser: the cookie's SHA-256, until it expires or the user signs out."""

    __tablename__ = "login_session"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("app_user.id", ondelete="CASCADE"), index=True)
    digest: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class WorkerSeen(Base):
    """A job worker that is running, or was until its heartbeat stopped: the health page's list.
    Each writes its row on start, its heartbeat while it lives, and removes it when it stops."""

    __tablename__ = "worker_seen"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    kind: Mapped[str] = mapped_column(String(20))  # embedded (in the server), standalone, cluster
    host: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
