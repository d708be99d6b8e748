"""The server: one process with the API and the dashboard (uvicorn), the job worker and the 3D
viewer (viser), built here and connected (the API's /api/viewer/focus drives the viewer it is
given); neither face imports the other."""

from __future__ import annotations

import uvicorn

from . import __version__
from .api.app import create_app
from .api.security import default_allowed_hosts
from .errors import SlamdeskError
from .hosts import is_loopback
from .store import Store
from .store.users import any_users
from .viewer import MapViewer


def serve(data: str | None, host: str, port: int, worker: bool = True, viewer_port: int | None = 8080,
          viewer_points: int = 200_000, allowed_hosts: list[str] | None = None, cluster: bool = False) -> None:
    """The API and the dashboard (uvicorn), the job worker and the viser viewer, in one process."""
    store = Store(data)
    with store.session() as s:
        has_users = any_users(s)
    if not is_loopback(host) and not has_users:
        raise SlamdeskError(f"refusing to serve on {host} with no users: anyone who reaches it could change "
                            "the project. Add one first (slamdesk users add NAME --role admin), or serve on "
                            "127.0.0.1")
    hosts = default_allowed_hosts(host) | {h.lower() for h in allowed_hosts or []}
    viewer, viewer_url = None, None
    if viewer_port:
        # viser has no sign-in: it is only ever reachable from this machine
        viewer = MapViewer(store, host="127.0.0.1", port=viewer_port, max_cloud_points=viewer_points)
        viewer_url = f"http://127.0.0.1:{viewer.port}"
        if not is_loopback(host):
            print(f"slamdesk: the 3D viewer listens on {viewer_url} only (it has no sign-in); reach it from "
                  f"another machine through an SSH tunnel (ssh -L {viewer.port}:127.0.0.1:{viewer.port} ...)")
    print(f"slamdesk {__version__}: data {store.data_dir}; dashboard http://{host}:{port}/  API "
          f"http://{host}:{port}/docs" + (f"  viewer {viewer_url}" if viewer_url else "")
          + ("" if has_users else "  (no users: one local user, loopback only)"))
    try:
        uvicorn.run(create_app(store, worker=worker, viewer_url=viewer_url, viewer=viewer, host=host,
                               allowed_hosts=hosts, cluster=cluster), host=host, port=port, log_level="info")
    finally:
        if viewer is not None:
            viewer.stop()
