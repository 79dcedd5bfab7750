"""What the command-line tools print when something goes wrong, in one place.

Two kinds of failure, two kinds of output:

* a failure the program foresees (a bad file, config value or plugin combination, a
  busy or unwritable run directory, a full disk) is one line on stderr naming what to fix,
  and exit status 2 (:data:`EXIT_USAGE`);
* anything else is a bug: its traceback, then one line saying where to report it (the
  plugin's authors when the innermost frame is a third-party plugin's code), and exit
  status 1 (:data:`EXIT_BUG`).

Text that comes from input files (marker names, labels, paths) may hold control
characters; :func:`printable` escapes them, so that no file can move the cursor, clear
the terminal, or split an error into several lines.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import NoReturn, TextIO

from bayesmotion.errors import BayesmotionError

EXIT_OK = 0
EXIT_BUG = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130          # the shell's 128 + SIGINT
EXIT_TERMINATED = 143           # 128 + SIGTERM

_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def printable(text: object, *, keep_newlines: bool = False) -> str:
    """``text`` with every control character (C0, DEL, C1, and the Unicode line and
    paragraph separators) written as an escape such as ``\\x1b``; newlines kept only if
    asked (a multi-line listing), never in a one-line error."""
    out = []
    for char in str(text):
        code = ord(char)
        if char == "\n" and keep_newlines:
            out.append(char)
        elif code < 0x20 or code == 0x7F or 0x80 <= code < 0xA0 or code in (0x2028, 0x2029):
            out.append(_ESCAPES.get(char, f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"))
        else:
            out.append(char)
    return "".join(out)


class OneLineParser(argparse.ArgumentParser):
    """argparse, with its usage errors as one line (argparse prints the usage, then the
    error) and the same exit status as every other foreseen failure."""

    def error(self, message: str) -> NoReturn:
        error_line(self.prog, f"{message} (see {self.prog} --help)")
        sys.exit(EXIT_USAGE)


def error_line(program: str, message: object, stream: TextIO | None = None) -> None:
    """Print ``PROGRAM: error: MESSAGE`` as exactly one line."""
    print(f"{program}: error: {printable(message)}", file=stream or sys.stderr)


def os_error_message(exc: OSError) -> str:
    """An OSError as the user needs it: the file and what the system said of it."""
    names = [name for name in (exc.filename, exc.filename2) if name]
    what = exc.strerror or str(exc) or type(exc).__name__
    return f"{' -> '.join(str(n) for n in names)}: {what}" if names else what


def plugin_of_traceback(exc: BaseException, plugin_modules: dict[str, str]) -> str | None:
    """The plugin (``"name (distribution)"``) whose code raised ``exc``: the innermost
    traceback frame in one of ``plugin_modules`` (module name -> label), if any."""
    found = None
    for frame, _ in traceback.walk_tb(exc.__traceback__):
        module = str(frame.f_globals.get("__name__", ""))
        for prefix, label in plugin_modules.items():
            if module == prefix or module.startswith(prefix + "."):
                found = label
    return found


def report_bug(program: str, exc: BaseException, plugin: str | None = None,
               stream: TextIO | None = None) -> int:
    """Print the traceback of an unforeseen exception and where to report it; returns
    the exit status for a bug."""
    stream = stream or sys.stderr
    traceback.print_exception(exc, file=stream)
    if plugin:
        where = (f"the error was raised in plugin {plugin}: please report it to that "
                 f"plugin's authors, with the command line and the traceback above")
    else:
        where = ("this is a bug in bayesmotion: please report it with the command line "
                 "and the traceback above")
    print(f"{program}: internal error: {printable(where)}", file=stream)
    return EXIT_BUG


def is_foreseen(exc: BaseException) -> bool:
    """Whether ``exc`` is a failure the program foresees (input, environment), not a bug."""
    return isinstance(exc, (BayesmotionError, OSError))


def handle(program: str, exc: BaseException,
           plugin_modules: dict[str, str] | None = None) -> int:
    """Print ``exc`` as the command line should and return the exit status."""
    if isinstance(exc, KeyboardInterrupt):
        error_line(program, "interrupted")
        return EXIT_INTERRUPTED
    if isinstance(exc, BayesmotionError):
        error_line(program, exc)
        return EXIT_USAGE
    if isinstance(exc, OSError):
        error_line(program, os_error_message(exc))
        return EXIT_USAGE
    from bayesmotion.outputs.run_directory import Terminated

    if isinstance(exc, Terminated):
        error_line(program, "terminated")
        return EXIT_TERMINATED
    return report_bug(program, exc, plugin_of_traceback(exc, plugin_modules or {}))


def flush_quietly() -> None:
    """Flush stdout and stderr, ignoring a closed pipe (``bayesmotion plugins | head``)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            # Python would print a second error at exit for the broken pipe; point stdout
            # at /dev/null instead, as the Python documentation advises.
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, stream.fileno())
            except (OSError, ValueError):
                pass
            finally:
                os.close(devnull)
