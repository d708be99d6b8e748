from __future__ import annotations

from fastapi import APIRouter, Depends, status
from sqlalchemy.orm import Session

from ...errors import Conflict
from ...store import models as m
from ...store import repo
from ..deps import get_session
from ..paging import Page, page
from ..security import as_admin, as_viewer
from ..schemas import ProjectCreate, ProjectOut

router = APIRouter(prefix="/api/projects", tags=["projects"], dependencies=[Depends(as_viewer)])


@router.get("", response_model=list[ProjectOut])
def list_projects(pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    return pg.of_query(s, repo.projects_query())


@router.post("", response_model=ProjectOut, status_code=status.HTTP_201_CREATED)
def create_project(body: ProjectCreate, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_admin)):
    if repo.project_named(s, body.name) is not None:
        raise Conflict(f"a project named {body.name!r} already exists")
    p = m.Project(name=body.name, description=body.description)
    s.add(p)
    s.flush()
    repo.log_event(s, actor, "create", "project", p.id, p.id, name=p.name)
    return p


@router.get("/{project_id}", response_model=ProjectOut)
def get_project(project_id: int, s: Session = Depends(get_session, scope="function")):
    return repo.get_or_404(s, m.Project, project_id)


@router.delete("/{project_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_project(project_id: int, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_admin)):
    p = repo.get_or_404(s, m.Project, project_id)
    if repo.jobs(s, project_id, active_only=True):
        raise Conflict(f"project {project_id} has a job queued or running; cancel it first")
    s.delete(p)
    repo.log_event(s, actor, "delete", "project", project_id, None, name=p.name)
