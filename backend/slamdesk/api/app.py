"""The FastAPI app: API routers, the dashboard's build output at /, and the job worker."""

from __future__ import annotations

import math
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from sqlalchemy.exc import OperationalError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..errors import Conflict, InputError, NotFound
from ..jobs import Worker
from ..jobs.cluster import Dispatcher
from ..store import Store
from ..hosts import is_loopback
from .limits import limits
from .routers import auth, jobs, projects, recordings, review, survey, workers
from .security import RequestGuard, as_reviewer, as_viewer, default_allowed_hosts
from .schemas import Health, ViewerAddress, ViewerFocus, ViewerFocusOut

STATIC = Path(__file__).resolve().parent.parent / "static"


def create_app(store: Store, worker: bool = True, viewer_url: str | None = None, viewer=None,
               host: str = "127.0.0.1", allowed_hosts: set[str] | None = None, cluster: bool = False) -> FastAPI:
    """The API; `viewer` (a MapViewer in the same process, or None) answers /api/viewer/focus.
    `host` is the address it is served on: on loopback, with no users, it runs as one local
    user; `allowed_hosts` the names it answers to (default: loopback, that address, this
    machine's names and SLAMDESK_ALLOWED_HOSTS). `cluster`: no worker here; a queued job is
    handed to the cluster's workers through procrastinate (jobs/cluster.py)."""
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        w = Worker(store).start() if worker and not cluster else None
        d = Dispatcher(store) if cluster else None
        app.state.worker = w
        app.state.wake_worker = w.wake if w else d.wake if d else (lambda: None)
        yield
        if w:
            w.stop()
        if d:
            d.close()

    app = FastAPI(title="slamdesk", version=__version__, lifespan=lifespan,
                  description="Mobile-mapping survey editor: recordings, jobs, maps, loop review.")
    app.state.store = store
    app.state.wake_worker = lambda: None
    app.state.local_mode = is_loopback(host)
    lim = limits()
    app.add_middleware(RequestGuard, allowed_hosts=allowed_hosts or default_allowed_hosts(host),
                       max_body=lim.max_body, max_upload=lim.max_upload)

    @app.exception_handler(InputError)
    async def _input_error(_: Request, e: InputError):
        return JSONResponse(status_code=422, content={"detail": str(e), "path": e.path, "line": e.line,
                                                      "field": e.field})

    @app.exception_handler(NotFound)
    async def _not_found(_: Request, e: NotFound):
        return JSONResponse(status_code=404, content={"detail": str(e)})

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, e: Conflict):
        return JSONResponse(status_code=409, content={"detail": str(e)})

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, e: RequestValidationError):
        # the errors echo the input: a NaN or Infinity in it must not make the answer invalid JSON
        return JSONResponse(status_code=422, content={"detail": _finite(jsonable_encoder(e.errors()))})

    @app.exception_handler(OperationalError)
    async def _busy(_: Request, e: OperationalError):
        text = str(e.orig).lower()
        if "locked" in text or "busy" in text or "could not obtain lock" in text:
            return JSONResponse(status_code=503, headers={"Retry-After": "5"},
                                content={"detail": "the database is busy (a long write holds it); try again shortly"})
        raise e

    @app.exception_handler(OverflowError)
    async def _overflow(_: Request, e: OverflowError):
        return JSONResponse(status_code=422, content={"detail": f"a number in the request is out of range: {e}"})

    @app.get("/api/health", response_model=Health, tags=["health"])
    def health():
        with store.engine.connect() as c:
            c.exec_driver_sql("SELECT 1")
        return Health(status="ok", version=__version__, database=store.engine.url.get_backend_name(),
                      worker=getattr(app.state, "worker", None) is not None)

    @app.get("/api/viewer", tags=["health"], dependencies=[Depends(as_viewer)], response_model=ViewerAddress)
    def viewer_address():
        """Where the 3D viewer (viser) listens, if this server started one."""
        return {"url": viewer_url}

    @app.post("/api/viewer/focus", tags=["health"], dependencies=[Depends(as_reviewer)], response_model=ViewerFocusOut)
    def viewer_focus(body: ViewerFocus):
        """Open the viewer on what the dashboard selected: a recording, a loop candidate (its
        review comes up) or a landmark; the viewer's cameras look at it."""
        if viewer is None:
            raise Conflict("this server runs no viewer (started with --no-viewer)")
        return viewer.focus(body.recording_id, candidate_id=body.candidate_id, landmark_id=body.landmark_id)

    app.include_router(auth.router)
    app.include_router(projects.router)
    app.include_router(recordings.router)
    app.include_router(jobs.router)
    app.include_router(review.router)
    app.include_router(survey.router)
    app.include_router(workers.router)

    if (STATIC / "index.html").is_file():
        app.mount("/", StaticFiles(directory=STATIC, html=True), name="dashboard")
    else:
        @app.get("/", include_in_schema=False)
        def no_dashboard():
            return HTMLResponse("<h1>slamdesk</h1><p>The dashboard is not built: run <code>npm ci && npm run build"
                                "</code>. The API is at <a href='/docs'>/docs</a>.</p>")
    return app


def _finite(v):
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v
