"""Pydantic schemas of the API."""

from __future__ import annotations

from datetime import datetime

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
