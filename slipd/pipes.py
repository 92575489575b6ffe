"""A command whose output goes into a pipe that closes early (``| head``)
ends quietly, as cat and grep do, instead of with a BrokenPipeError
traceback."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

# What a shell reports for a process ended by SIGPIPE (128 + 13).
EXIT_BROKEN_PIPE = 141


def quiet_on_broken_pipe(run: Callable[[], int]) -> int:
    """``run()``; if stdout's reader has gone, stdout is pointed at
    /dev/null (so that the interpreter's final flush cannot fail again) and
    EXIT_BROKEN_PIPE returned."""
    try:
        code = run()
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
        return EXIT_BROKEN_PIPE


__all__ = ["EXIT_BROKEN_PIPE", "quiet_on_broken_pipe"]
