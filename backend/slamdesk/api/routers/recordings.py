from __future__ import annotations

import shutil
import uuid
import zipfile
from pathlib import Path

import cv2
import numpy as np
from fastapi import APIRouter, Depends, File, Request, UploadFile, status
from fastapi.responses import FileResponse, Response
from starlette.background import BackgroundTask
from sqlalchemy.orm import Session

from ...errors import InputError, NotFound
from ...export.occupancy import occupancy_image_of
from ...jobs import create_job
from ...jobs.products import export_products
from ...slam.submaps import grid_spec
from ...store import Store
from ...store import models as m
from ...store import repo
from ..deps import get_session, get_store
from ..paging import Page, page
from ..limits import limits
from ..security import as_admin, as_viewer
from ..schemas import ImportRequest, JobOut, MapGeometry, RecordingOut

router = APIRouter(tags=["recordings"], dependencies=[Depends(as_viewer)])
UPLOAD_CHUNK = 1 << 20
MAX_ZIP_MEMBERS = 200_000
# file -> (the product that writes it, its key in export_products' answer)
EXPORTS = {"trajectory.tum": ("trajectory", "trajectory"), "map.pgm": ("map", "map"),
           "map.yaml": ("map", "map_yaml"), "graph.g2o": ("graph", "graph"),
           **{name: (name, name) for name in ("cloud.ply", "cloud.las", "cloud.laz", "cloud.e57")}}


def _queue_import(store: Store, project_id: int, path: Path, options: dict, process: bool, actor: str) -> JobOut:
    options = {k: v for k, v in options.items() if v is not None}
    job_id = create_job(store, project_id, input_path=str(path), input_options=options,
                        stages_=None if process else ["import"], actor=actor)
    with store.session() as s:
        return JobOut.model_validate(s.get(m.Job, job_id))


@router.get("/api/projects/{project_id}/recordings", response_model=list[RecordingOut])
def list_recordings(project_id: int, pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    repo.get_or_404(s, m.Project, project_id)
    return pg.of_query(s, repo.recordings_query(project_id))


@router.post("/api/projects/{project_id}/recordings/import", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED)
def import_path(project_id: int, body: ImportRequest, request: Request, store: Store = Depends(get_store),
                actor: str = Depends(as_admin)):
    """Import a file or folder already on the server: it must lie in `incoming/` of the data
    folder (given relative to the data folder, e.g. incoming/survey.bag)."""
    with store.session() as s:
        repo.get_or_404(s, m.Project, project_id)
    p = store.importable(body.path)
    job = _queue_import(store, project_id, p, body.options.model_dump(), body.process, actor)
    request.app.state.wake_worker()
    return job


@router.post("/api/projects/{project_id}/recordings/upload", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED)
def upload(project_id: int, request: Request, file: UploadFile = File(...), process: bool = True,
           store: Store = Depends(get_store), actor: str = Depends(as_admin)):
    """Upload a recording file (CARMEN log, ROS 1 bag) or a .zip of a folder (ROS 2 bag, recording folder)."""
    with store.session() as s:
        repo.get_or_404(s, m.Project, project_id)
    name = Path((file.filename or "upload").replace("\\", "/")).name
    if not name or name.startswith(".") or len(name) > 200 or "\x00" in name:
        raise InputError((file.filename or "")[:200], "is not a usable file name (1-200 characters, not starting "
                                                      "with '.')", field="file")
    dest_dir = store.path("uploads") / uuid.uuid4().hex[:12]
    dest_dir.mkdir(parents=True)
    dest = dest_dir / name
    try:
        with open(dest, "wb") as f:
            while chunk := file.file.read(UPLOAD_CHUNK):
                f.write(chunk)
        target = dest
        if zipfile.is_zipfile(dest):
            target = _unzip(dest, dest_dir / "unzipped")
        job = _queue_import(store, project_id, target, {}, process, actor)
    except BaseException:
        shutil.rmtree(dest_dir, ignore_errors=True)
        raise
    request.app.state.wake_worker()
    return job


def _unzip(zpath: Path, out: Path) -> Path:
    """Unzip an upload, refusing members that lead outside it and archives that unpack to more
    than the cap (a zip bomb: the sizes in its directory bound what zipfile extracts)."""
    cap = limits().max_unzipped
    try:
        with zipfile.ZipFile(zpath) as z:
            infos = z.infolist()
            if len(infos) > MAX_ZIP_MEMBERS:
                raise InputError(zpath.name, f"holds {len(infos):,} files; at most {MAX_ZIP_MEMBERS:,} are taken",
                                 field="file")
            total = sum(i.file_size for i in infos)
            if total > cap:
                raise InputError(zpath.name, f"unpacks to {total:,} bytes, more than this server takes ({cap:,}; "
                                             "SLAMDESK_MAX_UNZIPPED_MB)", field="file")
            free = shutil.disk_usage(out.parent).free
            if total > free:
                raise InputError(zpath.name, f"unpacks to {total:,} bytes; the data folder has {free:,} free",
                                 field="file")
            for info in infos:
                target = (out / info.filename).resolve()
                if not target.is_relative_to(out.resolve()):
                    raise InputError(zpath.name, f"member {info.filename!r} points outside the archive", field="file")
            z.extractall(out)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError) as e:
        raise InputError(zpath.name, f"cannot be unzipped: {e}", field="file") from None
    entries = [p for p in out.iterdir() if not p.name.startswith("__MACOSX")]
    return entries[0] if len(entries) == 1 and entries[0].is_dir() else out


@router.get("/api/recordings/{recording_id}", response_model=RecordingOut)
def get_recording(recording_id: int, s: Session = Depends(get_session, scope="function")):
    return repo.get_or_404(s, m.Recording, recording_id)


def map_raster(store: Store, recording_id: int, max_px: int):
    """The fused map image (min-pooled down to max_px), its lower-left corner and cell size."""
    with store.session() as s:
        repo.get_or_404(s, m.Recording, recording_id)
        submaps = repo.load_submaps(s, recording_id)
        cfg = repo.config_of_recording(s, recording_id)
    if not submaps:
        raise NotFound(f"recording {recording_id} has no map yet: run the slam stage")
    img, origin = occupancy_image_of([sm.grid for sm in submaps], grid_spec(cfg.map), cfg.map.occupied_threshold)
    scale = max(int(np.ceil(max(img.shape) / max(max_px, 1))), 1)
    if scale > 1:  # min-pool so that one-cell walls survive the downscale
        h, w = (img.shape[0] // scale) * scale, (img.shape[1] // scale) * scale
        # crop from the top: the lower-left corner (the origin) stays where it was
        img = img[img.shape[0] - h:, :w].reshape(h // scale, scale, w // scale, scale).min(axis=(1, 3))
    return img, origin, cfg.map.resolution * scale


@router.get("/api/recordings/{recording_id}/map.png")
def map_preview(recording_id: int, store: Store = Depends(get_store), max_px: int = 1600):
    """The fused 2D map as a PNG for the dashboard (occupied black, free white, unknown grey);
    its geometry is `map.json` with the same max_px."""
    img, _, _ = map_raster(store, recording_id, max_px)
    ok, png = cv2.imencode(".png", img)
    return Response(png.tobytes(), media_type="image/png")


@router.get("/api/recordings/{recording_id}/map.json", response_model=MapGeometry)
def map_geometry(recording_id: int, store: Store = Depends(get_store), max_px: int = 1600):
    """Where map.png lies in the map frame: its lower-left corner, metres per pixel, size."""
    img, origin, res = map_raster(store, recording_id, max_px)
    return {"origin": list(origin), "resolution": res, "width": int(img.shape[1]), "height": int(img.shape[0])}


@router.get("/api/recordings/{recording_id}/exports/{name}")
def download_export(recording_id: int, name: str, store: Store = Depends(get_store)):
    """The products, written from the current state: trajectory.tum, map.pgm, map.yaml, graph.g2o,
    and the cloud as cloud.ply, cloud.las, cloud.laz or cloud.e57."""
    if name not in EXPORTS:
        raise NotFound(f"no export named {name!r}; available: {', '.join(EXPORTS)}")
    with store.session() as s:
        repo.get_or_404(s, m.Recording, recording_id)
        cfg = repo.config_of_recording(s, recording_id)
    product, key = EXPORTS[name]
    # each download writes its own folder, removed once sent: two downloads never share a file
    out = store.path(f"tmp/export-{recording_id}-{uuid.uuid4().hex}")
    try:
        files = export_products(store, recording_id, out, cfg, only=(product,))
        if key not in files:
            stage = "cloud" if name.startswith("cloud.") else "slam"
            raise NotFound(f"recording {recording_id} has no {name} yet: run the {stage} stage")
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return FileResponse(out / name, filename=name, background=BackgroundTask(shutil.rmtree, out, ignore_errors=True))


@router.get("/api/recordings/{recording_id}/cloud")
def cloud_summary(recording_id: int, store: Store = Depends(get_store)) -> dict:
    """The latest cloud: how many points, how many coloured, its bounds, the graph version it
    was built from, and the export names."""
    with store.session() as s:
        repo.get_or_404(s, m.Recording, recording_id)
        row = repo.latest_cloud(s, recording_id)
        return {"id": row.id, "num_points": row.num_points, "graph_version": row.graph_version,
                "created_at": row.created_at.isoformat(), **row.summary,
                "exports": [n for n in EXPORTS if n.startswith("cloud.")]}
