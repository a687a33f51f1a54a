"""The console scripts (``ag2manip-*``), and the one way each of them ends on bad input."""

from __future__ import annotations

import atexit
import functools
import gc
import os
import sys
from collections.abc import Callable

import draccus

from lerobot_ag2manip.errors import DEBUG_ENV, exit_code


class FlagError(ValueError):
    """A flag value that its config refuses (draccus' wrapping taken off)."""


def parse_flags[T](config_class: type[T]) -> T:
    """``draccus.parse``, with the reason a config refuses a flag value as the error, not draccus' wrapper
    ("Couldn't instantiate class ...")."""
    try:
        return draccus.parse(config_class)
    except draccus.utils.ParsingError as err:
        cause = err.__cause__
        while isinstance(cause, draccus.utils.ParsingError) and cause.__cause__ is not None:
            cause = cause.__cause__
        raise FlagError(str(cause or err)) from None


def skip_collecting_at_exit() -> None:
    """From now on, and at the interpreter's exit, the objects of this process are not garbage-collected one
    by one: a process that imported torch and LeRobot spent 1.3-1.5 s shutting down, 0.3 s frozen
    (BENCHMARKS.md, "What a process pays before its first step"). Exit still joins threads, runs atexit
    handlers and clears modules, so files and datasets close as they do otherwise."""
    gc.disable()
    gc.freeze()


def console_script(program: str) -> Callable[[Callable[[], None]], Callable[[], None]]:
    """The entry point of ``program``: bad input ends in one line on stderr with exit code 2, a run that
    cannot go on in one line with exit code 1 (``errors.exit_code``); a bug keeps its traceback, and so does
    everything with ``AG2MANIP_DEBUG=1``."""

    def wrap(main: Callable[[], None]) -> Callable[[], None]:
        @functools.wraps(main)
        def run() -> None:
            atexit.unregister(skip_collecting_at_exit)  # once, however often run() is called in a process
            atexit.register(skip_collecting_at_exit)
            try:
                main()
            except KeyboardInterrupt:
                print(f"{program}: interrupted", file=sys.stderr)
                sys.exit(130)
            except Exception as err:
                code = exit_code(err)
                if code is None or os.environ.get(DEBUG_ENV):
                    raise
                stopped = " stopped" if code == 1 else ""
                print(f"{program}{stopped}: {' '.join(str(err).split())}", file=sys.stderr)
                sys.exit(code)

        return run

    return wrap
