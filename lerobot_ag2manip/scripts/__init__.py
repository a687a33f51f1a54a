"""The console scripts (``ag2manip-*``)."""

from __future__ import annotations

import sys

import draccus


def parse_flags[T](config_class: type[T], program: str) -> T:
    """``draccus.parse``, with a flag value its config refuses reported as one line, not a traceback."""
    try:
        return draccus.parse(config_class)
    except draccus.utils.ParsingError as err:
        cause = err.__cause__
        while isinstance(cause, draccus.utils.ParsingError) and cause.__cause__ is not None:
            cause = cause.__cause__
        sys.exit(f"{program}: {cause or err}")
