"""Serving one studio session: the page, the video's frames, the session's files.

:func:`serve` runs until interrupted. It prints the page's address (with the token when the
server is reachable beyond this machine, :mod:`bayesmotion.studio.access`) once the server
listens, and opens it in the browser unless told not to. The URLs besides NiceGUI's own:
``/studio/frame/N`` (frame N of the video, PNG) and ``/studio/files/NAME`` (a file this
session wrote, by name).
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

import numpy as np

from bayesmotion.studio.access import SessionFiles, TokenGate, is_loopback
from bayesmotion.studio.model import StudioModel
from bayesmotion.studio.workspace import Workspace

log = logging.getLogger(__name__)


def frame_png(frames: np.ndarray, index: int) -> bytes:
    """Frame ``index`` of the video as PNG bytes (floats in [0, 1] or 8-bit, grey or RGB)."""
    import cv2

    frame = np.asarray(frames[index])
    if frame.dtype != np.uint8:
        frame = np.clip(np.nan_to_num(frame) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if frame.ndim == 3 and frame.shape[2] == 3:
        frame = frame[..., ::-1]                       # RGB -> OpenCV's BGR
    ok, encoded = cv2.imencode(".png", frame)
    if not ok:
        raise ValueError(f"frame {index} could not be encoded")
    return encoded.tobytes()


def address(host: str, port: int, token: str | None) -> str:
    """The studio's URL on ``host:port`` (an IPv6 host in brackets), with the token if any."""
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/" + (f"?token={token}" if token else "")


def serve(model: StudioModel, host: str = "127.0.0.1", port: int = 8080,
          token: str | None = None, open_browser: bool = True, stream: Any = None,
          overrides: list[str] | None = None) -> None:
    """Serve ``model``'s page on ``host:port`` until interrupted. ``token`` is required (and
    made by the caller) for any host but the loopback; ``overrides`` apply to every video
    opened from the page too."""
    from fastapi import Response
    from fastapi.responses import FileResponse
    from nicegui import Client, app, run, ui

    from bayesmotion.studio.page import Editing, StudioPage

    if not is_loopback(host) and not token:
        raise ValueError(f"host {host} is not the loopback: the studio needs a token there")
    stream = stream or sys.stdout
    files = SessionFiles()
    def connected(tab: str) -> bool:
        client = Client.instances.get(tab)
        return client is not None and client.has_socket_connection

    editing = Editing(connected)
    workspace = Workspace(model, overrides)
    cache: dict[int, bytes] = {}           # PNG frames of the video served now
    cached_for = [workspace.generation]
    app.add_middleware(TokenGate, token=None if is_loopback(host) else token)

    @app.get("/studio/frame/{index}")
    def frame(index: str) -> Response:
        frames = workspace.model.source.frames
        if not (index.isascii() and index.isdigit()) or int(index) >= len(frames):
            return Response("no such frame", status_code=404, media_type="text/plain")
        if cached_for[0] != workspace.generation:     # another video is served now
            cache.clear()
            cached_for[0] = workspace.generation
        number = int(index)
        if number not in cache:
            cache[number] = frame_png(frames, number)
        return Response(cache[number], media_type="image/png",
                        headers={"Cache-Control": "no-store"})

    @app.get("/studio/files/{name}")
    def session_file(name: str) -> Response:
        path = files.get(name)
        if path is None:
            return Response("no such file", status_code=404, media_type="text/plain")
        return FileResponse(path, filename=path.name)

    @ui.page("/")
    def page() -> None:
        StudioPage(workspace, files, editing, ui.context.client.id, run.io_bound).build()

    def announce() -> None:
        print(f"bayesmotion studio: {model.clip.name}, {model.n_frames} frames; open "
              f"{address(host, port, None if is_loopback(host) else token)}", file=stream,
              flush=True)

    app.on_startup(announce)
    # NiceGUI takes PYTEST_CURRENT_TEST for its own test harness (a fixed port, no browser):
    # a studio started by a user's own test suite is still a studio.
    os.environ.pop("PYTEST_CURRENT_TEST", None)
    show: bool | str = False
    if open_browser:
        show = True if is_loopback(host) else f"/?token={token}"
    ui.run(host=host, port=int(port), reload=False, show=show,
           title="bayesmotion studio", show_welcome_message=False, favicon="🏃",
           reconnect_timeout=10.0)
