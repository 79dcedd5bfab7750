"""Who may load what from a studio's server.

The server binds the loopback address unless told otherwise. Bound to any other address it
is reachable by others on the network, so, as Jupyter does, every request must then carry
the session's token: in the address the studio prints (``?token=...``), after which the
browser keeps it in a cookie for the page's own requests and its websocket. A request
without it is refused (403) before it reaches the page.

The server's own files are the video's frames (by number) and the files this session wrote
(by name, from the list of what it wrote); no URL names a path on disk, so ``..`` or an
absolute path in a URL finds nothing (404).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from http.cookies import SimpleCookie
from pathlib import Path
from urllib.parse import parse_qs

COOKIE = "bayesmotion_studio_token"
LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1) or ``localhost``."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh unguessable token (24 random bytes, URL-safe) for a studio session's address."""
    return secrets.token_urlsafe(24)


class TokenGate:
    """ASGI middleware: a request (HTTP or websocket) passes with the token in its query
    string or cookie; a passing query token is set as a cookie for the page's own
    requests. ``token`` None lets everything through (loopback)."""

    def __init__(self, app, token: str | None = None) -> None:
        self.app, self.token = app, token

    def _presented(self, scope) -> tuple[str | None, bool]:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return query["token"][0], True
        for name, value in scope.get("headers", []):
            if name == b"cookie":
                cookie = SimpleCookie()
                try:
                    cookie.load(value.decode("latin-1"))
                except Exception:  # noqa: BLE001 - a malformed cookie presents no token
                    continue
                if COOKIE in cookie:
                    return cookie[COOKIE].value, False
        return None, False

    async def __call__(self, scope, receive, send):
        if self.token is None or scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        presented, in_query = self._presented(scope)
        if presented is None or not hmac.compare_digest(presented.encode(),
                                                        self.token.encode()):
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
                return
            body = (b"403: this studio is served beyond this machine and needs its token: "
                    b"open the address it printed (with ?token=...)")
            await send({"type": "http.response.start", "status": 403,
                        "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                                    (b"content-length", str(len(body)).encode())]})
            await send({"type": "http.response.body", "body": body})
            return
        if not in_query or scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_cookie(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers.append((b"set-cookie", f"{COOKIE}={self.token}; Path=/; HttpOnly; "
                                               f"SameSite=Strict".encode()))
                message = {**message, "headers": headers}
            await send(message)

        return await self.app(scope, receive, send_with_cookie)


class SessionFiles:
    """The files a session wrote, served by name only: a name not on the list (``..``,
    an absolute path, anything else) is not found."""

    def __init__(self) -> None:
        self._files: dict[str, Path] = {}

    def add(self, path: Path) -> str:
        """Serve ``path`` under its file name; returns the name."""
        path = Path(path)
        self._files[path.name] = path
        return path.name

    def get(self, name: str) -> Path | None:
        path = self._files.get(name)
        return path if path is not None and path.is_file() else None
