"""A test exporter written as the docs describe one, with Python's own open(): it makes no
folder, so the run must have made sequences/ before it writes."""

import json
from pathlib import Path
from typing import ClassVar

from bayesmotion import Exporter, MarkerTrack, hookimpl


class PlainExporter(Exporter):
    name: ClassVar[str] = "plain"
    extension: ClassVar[str] = ".plain.json"
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        with open(path, "w", encoding="utf-8") as stream:
            json.dump({"frames": int(track.markers.shape[0]), "fps": track.fps}, stream)
        return path


@hookimpl
def bayesmotion_plugins():
    return [PlainExporter]
