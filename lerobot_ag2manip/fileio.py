"""Output that is never half-written: build it beside the target, then swap it in."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path


def swap_into_place(work: Path, target: Path) -> None:
    """Replace ``target`` (if any) by the finished directory ``work``; the old one is removed only after
    the new one is in place."""
    old = target.parent / f".{target.name}.old"
    if old.exists():
        shutil.rmtree(old)
    if target.exists():
        target.rename(old)
    work.rename(target)
    if old.exists():
        shutil.rmtree(old)


def write_dir(target: Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp)`` on a fresh sibling directory, then swap it in for ``target``."""
    tmp = target.parent / f".{target.name}.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write(tmp)
    swap_into_place(tmp, target)
