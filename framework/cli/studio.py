"""``bayesmotion studio [PATH] [OVERRIDES...]``: the interactive correction tool in the browser.

PATH is a video file, a folder of images, a finished video run's directory, or nothing for
the synthetic walk (:mod:`bayesmotion.studio.loading`); OVERRIDES are Hydra overrides as for
a run (``prior.n_components=30``). The springs placed in the page are saved as
``OUTPUT/springs.csv`` after every change, and the page prints the command that replays
them as a batch run.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from bayesmotion.cli import console
from bayesmotion.errors import ConfigError


def parse(argv: list[str]) -> argparse.Namespace:
    """The command line: PATH (at most one word without ``=``), overrides, options."""
    parser = console.OneLineParser(
        prog="bayesmotion studio",
        description="Correct the estimated figure on the video in the browser: drag any "
                    "marker on any frame to place a spring; the touched segments are "
                    "solved again.")
    parser.add_argument("items", nargs="*", metavar="PATH_OR_OVERRIDE",
                        help="a video file, a folder of images or a finished video run's "
                             "directory (nothing: the synthetic walk), then Hydra overrides "
                             "(KEY=VALUE)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1; any other needs the "
                             "token printed in the address)")
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    parser.add_argument("--no-browser", action="store_true",
                        help="print the address only, do not open a browser")
    parser.add_argument("--output", type=Path, default=None, metavar="DIR",
                        help="where the springs and exports go (default "
                             "outputs/studio/NAME); springs saved there are resumed")
    parser.add_argument("--sequence", default=None,
                        help="which test sequence of a run with several to edit")
    args = parser.parse_args(argv)
    paths = [item for item in args.items if "=" not in item]
    if len(paths) > 1:
        parser.error(f"one PATH at most, got {', '.join(paths)}")
    if not 0 < args.port < 65536:
        parser.error(f"--port must be 1 to 65535, got {args.port}")
    args.path = paths[0] if paths else None
    args.overrides = [item for item in args.items if "=" in item]
    return args


def check_port_free(host: str, port: int) -> None:
    """Refuse a port something already listens on (another studio: its address would be
    printed as this one's), as the server would bind it (``SO_REUSEADDR``: a port a studio
    just closed is free)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise ConfigError("--host", f"{host}: {exc.strerror or exc}") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            raise ConfigError("--port", f"{host}:{port} cannot be served "
                                        f"({exc.strerror or exc}; another studio?); choose "
                                        f"another --port") from None


def studio_command(argv: list[str]) -> int:
    """Estimate PATH's motion, then serve the page until interrupted; exit status 0."""
    args = parse(argv)
    try:
        import nicegui  # noqa: F401
    except ImportError:
        raise ConfigError("studio", "the studio needs its extra: pip install "
                                    "'bayesmotion[studio]'") from None
    from bayesmotion.studio.access import is_loopback, new_token
    from bayesmotion.studio.loading import load_source
    from bayesmotion.studio.model import StudioError, StudioModel
    from bayesmotion.studio.server import serve

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    check_port_free(args.host, args.port)      # before the estimate, not after it
    overrides = args.overrides
    print(f"bayesmotion studio: estimating {args.path or 'the synthetic walk'} ...",
          file=sys.stderr, flush=True)
    source = load_source(args.path, overrides, args.output, args.sequence)
    try:
        model = StudioModel(source)
    except StudioError as exc:
        raise ConfigError("studio", str(exc)) from None
    token = None if is_loopback(args.host) else new_token()
    serve(model, args.host, args.port, token, open_browser=not args.no_browser,
          overrides=overrides)
    return 0
