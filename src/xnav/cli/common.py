"""What every command shares: argument parsing, the error contract, atomic outputs.

The contract: a user's mistake (an :class:`~xnav.errors.XnavError`) prints one line,
``xnav CMD: error: MESSAGE``, on stderr and returns exit status 2, with no output
file left behind. Outputs are written to a temporary file beside the target and
renamed into place only when complete.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys
import tempfile
from pathlib import Path

from xnav.errors import XnavError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors also exit with 2, on one line
        self.print_usage(sys.stderr)
        raise XnavError(message)


def parser(command: str, description: str) -> argparse.ArgumentParser:
    return _Parser(prog=f"xnav {command}", description=description)


def command(name: str):
    """Decorate ``main(argv)`` so that XnavError becomes a one-line message and status 2."""

    def wrap(func):
        @functools.wraps(func)
        def main(argv=None):
            try:
                return int(func(argv) or 0)
            except XnavError as exc:
                print(f"xnav {name}: error: {exc}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                print(f"xnav {name}: interrupted", file=sys.stderr)
                return 130

        return main

    return wrap


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = True):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success only."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise XnavError(f"{path}: exists; remove it or pass --overwrite")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise XnavError(f"{path}: the folder {parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=parent)
    os.close(fd)
    os.unlink(tmp)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
