"""What the viewer's parts share: MapViewer (app.py) sets all of it; each panel and the follower
inherits this so that the type checker knows what they may use of the others."""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

if TYPE_CHECKING:
    import viser

    from ..store import Store
    from .scene import SceneData


class ViewerParts:
    store: Store
    server: viser.ViserServer
    scene: SceneData | None
    handles: dict[str, list[Any]]  # the scene's handles per layer
    layer_boxes: dict[str, Any]  # the layers' checkboxes
    status: Any  # the status line (markdown)
    recording_select: Any
    candidate: Any  # the candidate under review (dropdown)
    measure_points: list[np.ndarray]
    _lock: threading.RLock
    _stopped: threading.Event
    _marks: tuple[int, int]
    _queue: dict[int, str]
    _placing: str | None
    _lm_clicks: dict[str, np.ndarray | None]
    _click_marks: dict[str, Any]
    _preview: tuple[Any, Any, Any] | None  # the running job's map so far: folder, caption, image
    _preview_at: tuple[int, Any] | None

    def _shown(self) -> SceneData:
        """The recording on screen; an action that needs one says so if there is none."""
        if self.scene is None:
            raise ValueError("no recording is shown: pick one (or wait for its first job to finish)")
        return self.scene

    if TYPE_CHECKING:  # defined by MapViewer or one of the panels
        def show(self, recording_id: int) -> None: ...
        def recording_ids(self) -> list[int]: ...
        def load_queue(self) -> list[int]: ...
        def select_candidate(self, candidate_id: int | None = None) -> None: ...
        def _read_marks(self) -> tuple[int, int]: ...
        def _actor(self) -> str: ...
        def _show_undo(self) -> None: ...
        @staticmethod
        def _guard(text: Any, action: Callable[[], object]) -> None: ...
