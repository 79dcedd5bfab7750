"""Every view of the one recording a fold fuses, and their agreement before the solve.

A fused run has one keypoint observation per camera: the experiment's own detections
(``keypoints.path`` through ``camera``) and each further view's, which its observation reads
while it is bound (``ObservationContext.read_keypoints``). :class:`KeypointViews` hands out
those tracks and remembers each with its camera; once every observation is bound,
:meth:`KeypointViews.agree` drops the detections the other views outvote
(:func:`bayesmotion.imaging.triangulation.agreeing_views`, ``keypoints.consensus``) by
setting their confidence to zero, so every observation observes only agreeing detections.
The tracks handed out are this object's own copies: nothing the run read is changed.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any, Callable

import numpy as np

from bayesmotion.imaging.triangulation import agreeing_views
from bayesmotion.keypoints.tracking import KeypointTrack

log = logging.getLogger(__name__)


def _own(tracks: dict[str, KeypointTrack]) -> dict[str, KeypointTrack]:
    return {name: dataclasses.replace(track, confidence=np.array(track.confidence, float))
            for name, track in tracks.items()}


class KeypointViews:
    """The fold's keypoint tracks by view: ``tracks`` (the experiment's, seen by
    ``camera``), and those ``read`` (``read(path, person, point, camera, frame, key=)``, as
    :func:`bayesmotion.pipeline.keypoint_input.view_tracks`) hands further views."""

    def __init__(self, tracks: dict[str, KeypointTrack], camera: Any,
                 read: Callable[..., dict[str, KeypointTrack]]) -> None:
        self.tracks = _own(tracks)
        self._read = read
        self._views: dict[tuple, tuple[str, Any, dict[str, KeypointTrack]]] = {}
        if self.tracks and camera is not None:
            label = next(iter(self.tracks.values())).source
            self._views[("keypoints.path",)] = (label, camera, self.tracks)

    def read(self, path: str, person: str, point: list[float] | None, camera: Any = None,
             frame: int | None = None, *, key: str) -> dict[str, KeypointTrack]:
        """A further view's tracks; the same ones again when an observation is bound
        twice (a ``compare_without`` solve), agreement included. ``key``: the view's
        options in the config, which a refusal of its person names."""
        seen_by = getattr(getattr(camera, "config", None), "name", None)
        view = (str(path), str(person), None if point is None else tuple(point), frame,
                seen_by)
        if view not in self._views:
            self._views[view] = (str(path), camera,
                                 _own(self._read(path, person, point, camera, frame,
                                                 key=key)))
        return self._views[view][2]

    def each(self) -> list[tuple[str, Any, dict[str, KeypointTrack]]]:
        """Every view so far: its label (the file), its camera and its tracks by sequence,
        the experiment's own first."""
        return list(self._views.values())

    def agree(self, gate_px: float | None, min_confidence: float) -> dict[str, Any] | None:
        """Drop the outvoted detections of every sequence seen by several views; what was
        dropped, per view (for results.json), or None where nothing was judged."""
        views = list(self._views.values())
        if gate_px is None or len(views) < 2:
            return None
        cameras = [camera for _, camera, _ in views]
        unable = [c for c in cameras if "rays" not in getattr(c, "capabilities", ())]
        if unable:
            log.warning("keypoints.consensus: the views are fused unchecked: camera '%s' "
                        "does not declare 'rays' (it cannot back-project pixels)",
                        getattr(unable[0], "name", None))
            return None
        report = {"gate_px": float(gate_px), "views": [label for label, _, _ in views],
                  "sequences": {}}
        for sequence in views[0][2]:
            tracks = [own.get(sequence) for _, _, own in views]
            if any(t is None for t in tracks):
                continue
            length = min(t.n_frames for t in tracks)
            names = tracks[0].layout.names
            index = [[t.layout.index(n) for n in names] for t in tracks]
            pixels = np.stack([t.pixels[:length][:, i] for t, i in zip(tracks, index)])
            confidence = np.stack([t.confidence[:length][:, i]
                                   for t, i in zip(tracks, index)])
            result = agreeing_views(cameras, pixels, confidence, float(gate_px),
                                    float(min_confidence))
            for view, (track, columns) in enumerate(zip(tracks, index)):
                block = track.confidence[:length]
                block[:, columns] = np.where(result.keep[view], block[:, columns], 0.0)
            report["sequences"][sequence] = {
                "judged": result.judged, "unresolved": result.unresolved,
                "dropped": result.dropped.tolist()}
            log.info("keypoints.consensus on '%s': %d of %d keypoint(s) seen by several "
                     "views had a view dropped (%s), %d with no two views agreeing",
                     sequence, int((~result.keep).any(axis=0).sum()), result.judged,
                     ", ".join(f"{label}: {n}" for label, n in
                               zip(report["views"], result.dropped.tolist())),
                     result.unresolved)
        return report
