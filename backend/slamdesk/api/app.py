"""The FastAPI app: API routers, the dashboard's build output at /, and the job worker."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..errors import Conflict, InputError, NotFound
from ..jobs import Worker
from ..store import Store
from .routers import jobs, projects, recordings, review, survey
from .schemas import Health, ViewerFocus

STATIC = Path(__file__).resolve().parent.parent / "static"


def create_app(store: Store, worker: bool = True, viewer_url: str | None = None, viewer=None) -> FastAPI:
    """The API; `viewer` (a MapViewer in the same process, or None) answers /api/viewer/focus."""
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        w = Worker(store).start() if worker else None
        app.state.worker = w
        app.state.wake_worker = w.wake if w else (lambda: None)
        yield
        if w:
            w.stop()

    app = FastAPI(title="slamdesk", version=__version__, lifespan=lifespan,
                  description="Mobile-mapping survey editor: recordings, jobs, maps, loop review.")
    app.state.store = store
    app.state.wake_worker = lambda: None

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

    @app.get("/api/health", response_model=Health, tags=["health"])
    def health():
        with store.engine.connect() as c:
            c.exec_driver_sql("SELECT 1")
        return Health(status="ok", version=__version__, database=store.engine.url.get_backend_name(),
                      data_dir=str(store.data_dir), worker=getattr(app.state, "worker", None) is not None)

    @app.get("/api/viewer", tags=["health"])
    def viewer_address():
        """Where the 3D viewer (viser) listens, if this server started one."""
        return {"url": viewer_url}

    @app.post("/api/viewer/focus", tags=["health"])
    def viewer_focus(body: ViewerFocus):
        """Open the viewer on what the dashboard selected: a recording, a loop candidate (its
        review comes up) or a landmark; the viewer's cameras look at it."""
        if viewer is None:
            raise Conflict("this server runs no viewer (started with --no-viewer)")
        return viewer.focus(body.recording_id, candidate_id=body.candidate_id, landmark_id=body.landmark_id)

    app.include_router(projects.router)
    app.include_router(recordings.router)
    app.include_router(jobs.router)
    app.include_router(review.router)
    app.include_router(survey.router)

    if (STATIC / "index.html").is_file():
        app.mount("/", StaticFiles(directory=STATIC, html=True), name="dashboard")
    else:
        @app.get("/", include_in_schema=False)
        def no_dashboard():
            return HTMLResponse("<h1>slamdesk</h1><p>The dashboard is not built: run <code>npm ci && npm run build"
                                "</code>. The API is at <a href='/docs'>/docs</a>.</p>")
    return app


def serve(data: str | None, host: str, port: int, worker: bool = True, viewer_port: int | None = 8080,
          viewer_points: int = 200_000) -> None:
    """The API and the dashboard (uvicorn), the job worker and the viser viewer, in one process."""
    import uvicorn

    store = Store(data)
    viewer, viewer_url = None, None
    if viewer_port:
        from ..viewer import MapViewer

        viewer = MapViewer(store, host=host, port=viewer_port, max_cloud_points=viewer_points)
        viewer_url = f"http://{host}:{viewer.port}"
    print(f"slamdesk {__version__}: data {store.data_dir}; dashboard http://{host}:{port}/  API "
          f"http://{host}:{port}/docs" + (f"  viewer {viewer_url}" if viewer_url else ""))
    try:
        uvicorn.run(create_app(store, worker=worker, viewer_url=viewer_url, viewer=viewer), host=host, port=port, log_level="info")
    finally:
        if viewer is not None:
            viewer.stop()
