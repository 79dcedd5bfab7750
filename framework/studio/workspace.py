"""The session a studio serves, and opening another video in its place from the page.

Opening builds the new session completely (:func:`~bayesmotion.studio.loading.load_source`,
the first solve) before it replaces the current one: a path that cannot be opened (missing,
an unreadable video, a bad run directory) is a :class:`~bayesmotion.studio.model.StudioError`
with the reason, and the current session and its saved springs stay as they were. Every open
tab follows a replacement (``generation`` counts them).
"""

from __future__ import annotations

import logging
import threading

from bayesmotion.errors import BayesmotionError
from bayesmotion.studio.loading import load_source
from bayesmotion.studio.model import StudioError, StudioModel

log = logging.getLogger(__name__)


class Workspace:
    """The current :class:`StudioModel`; ``overrides`` are the command line's, used for
    every video opened later too."""

    def __init__(self, model: StudioModel, overrides: list[str] | None = None) -> None:
        self.model = model
        self.overrides = list(overrides or [])
        self.generation = 0
        self._opening = threading.Lock()

    def open(self, path: str) -> StudioModel:
        """Make PATH (a video, a folder of images, a run directory; empty: the synthetic
        walk) the session served, or raise :class:`StudioError` and change nothing."""
        path = (path or "").strip()
        if not self._opening.acquire(blocking=False):
            raise StudioError("another video is being opened")
        try:
            try:
                model = StudioModel(load_source(path or None, self.overrides))
            except (BayesmotionError, OSError) as exc:
                raise StudioError(f"cannot open {path or 'the synthetic walk'}: {exc}") \
                    from exc
            self.model, self.generation = model, self.generation + 1
            log.info("studio: now serving %s (%d frames)", model.clip.name, model.n_frames)
            return model
        finally:
            self._opening.release()
