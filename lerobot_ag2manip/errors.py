"""The failures a user can act on, and how the console scripts tell them from bugs.

A command ends in one line on stderr, with no traceback, when it fails for a reason its user can fix:
- bad input (exit code 2): a ``ValueError``, a missing or existing path, an unreachable host, raised by this
  package's own checks (``INPUT_ERRORS``);
- a run that cannot go on (exit code 1): an ``Ag2ManipError``, e.g. a stage whose output cannot feed the
  next, a link to the arm that broke, a video that does not decode.
Anything else is a bug and keeps its traceback, as does everything with ``AG2MANIP_DEBUG=1``.
"""

from __future__ import annotations

from pathlib import Path

INPUT_ERRORS = (
    ValueError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
    ConnectionError,
)
DEBUG_ENV = "AG2MANIP_DEBUG"
# The package folders whose raise statements are deliberate checks (a ValueError from inside numpy is not).
_OWN_CODE = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "lerobot_env_ag2manip")


class Ag2ManipError(RuntimeError):
    """A run that cannot go on, for a reason its message names (and, where there is one, the way on)."""


def exit_code(err: BaseException) -> int | None:
    """2 for bad input, 1 for a run that cannot go on, ``None`` for a bug (it keeps its traceback)."""
    if isinstance(err, Ag2ManipError):
        return 1
    if isinstance(err, INPUT_ERRORS) and _raised_here(err):
        return 2
    return None


def _raised_here(err: BaseException) -> bool:
    tb = err.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    path = Path(tb.tb_frame.f_code.co_filename).resolve()
    return any(path.is_relative_to(root) for root in _OWN_CODE)
