"""Output that is never half-written: build it beside the target, then swap it in."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from lerobot_ag2manip.errors import Ag2ManipError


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


def partial_dir(target: Path) -> Path:
    """The sibling directory that ``target`` is built in before it is swapped into place: a run that stops
    leaves it there to be resumed or removed, and ``target`` whole or absent."""
    return target.parent / f".{target.name}.partial"


def write_dir(target: Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp)`` on a fresh sibling directory, then swap it in for ``target``."""
    tmp = partial_dir(target)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write(tmp)
    swap_into_place(tmp, target)


def write_file(target: Path, write: Callable[[Path], object]) -> None:
    """Call ``write(tmp)`` on a sibling file of this process's own, then rename it to ``target``: readers,
    and other processes writing the same file at the same time, never see half of one."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.partial")
    try:
        write(tmp)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)  # a write that failed leaves nothing behind


def with_defaults(recorded: dict, defaults: dict) -> dict:
    """``recorded`` (a run's settings as written then) with ``defaults`` for the keys it lacks, also inside a
    nested settings dict: a field added since, at the value the older run ran."""
    filled = {**defaults, **recorded}
    for key, default in defaults.items():
        if isinstance(default, dict) and isinstance(recorded.get(key), dict):
            filled[key] = {**default, **recorded[key]}
    return filled


def previous_run(
    output_dir: Path,
    *,
    resume: bool,
    overwrite: bool,
    what: str,
    summary: str,
    identity: dict,
    defaults: dict | None = None,
) -> dict:
    """The ``summary`` of the ``what`` (e.g. "recording") in ``output_dir`` when resuming, {} for a fresh
    start. Refuses an output dir that is not empty unless ``resume`` or ``overwrite``, replacing anything
    but a ``what``, and resuming one made with other ``identity`` settings (the summary's keys; ``defaults``
    fills those that older summaries lack, also inside a nested settings dict: a field added later)."""
    if resume and overwrite:
        raise ValueError("--resume and --overwrite contradict each other: pass one")
    exists = output_dir.exists() and any(output_dir.iterdir())
    if overwrite and exists and not (output_dir / summary).is_file():
        raise FileExistsError(
            f"--overwrite: {output_dir} is not a {what} (no {summary}); refusing to replace it"
        )
    if overwrite or not exists:
        if resume:
            raise FileNotFoundError(f"--resume: {output_dir} holds no {what} to resume")
        return {}
    if not resume:
        raise FileExistsError(
            f"--output_dir={output_dir} exists and is not empty: pass --resume, --overwrite or another dir"
        )
    if not (output_dir / summary).is_file():
        raise FileNotFoundError(f"--resume: {output_dir} has no {summary}; it is not a finished {what}")
    previous = with_defaults(json.loads((output_dir / summary).read_text()), defaults or {})
    for key, value in identity.items():
        made = previous.get(key)
        if made != value:
            if isinstance(made, dict) and isinstance(value, dict):  # name the one setting that differs
                field = next(k for k in {**made, **value} if made.get(k) != value.get(k))
                key, made, value = f"{key}.{field}", made.get(field), value.get(field)
            raise ValueError(f"--resume: {output_dir} was made with {key}={made!r}, not {value!r}")
    return previous


class InUseError(Ag2ManipError):
    """Another process holds the lock of what this one was about to write."""


@contextmanager
def advisory_lock(lock_file: Path) -> Iterator[str | None]:
    """Try to hold ``lock_file`` (an advisory lock the kernel drops when the process ends, however it ends)
    for the block, without waiting: yields None while this process holds it, or the holder's pid (as
    written in the file) when another process does. A killed holder's lock is free again at once."""
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_file, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            yield handle.read().strip() or "?"
            return
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield None
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextmanager
def exclusive(lock_file: Path, what: str):
    """Hold ``lock_file`` (see ``advisory_lock``) for the block; raises ``InUseError`` naming ``what`` and the
    holder's pid when another process holds it."""
    with advisory_lock(lock_file) as holder:
        if holder is not None:
            raise InUseError(f"{what} is in use by another process (pid {holder})")
        yield


def cache_dir(kind: str) -> Path:
    """Where results computed once per input are kept: ``$AG2MANIP_CACHE/<kind>`` (default
    ``~/.cache/lerobot_ag2manip/<kind>``)."""
    return Path(os.environ.get("AG2MANIP_CACHE", Path.home() / ".cache" / "lerobot_ag2manip")) / kind


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


Scheduling = tuple[int, int]  # a thread's scheduling policy (os.SCHED_*) and its priority


def thread_scheduling() -> Scheduling | None:
    """This thread's scheduling policy and priority (None where the OS has no such call)."""
    if not hasattr(os, "sched_getscheduler"):
        return None
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def set_thread_scheduling(scheduling: Scheduling | None) -> None:
    """Put this thread on ``scheduling`` (None: leave it); threads it starts afterwards inherit it."""
    if scheduling is not None and scheduling != thread_scheduling():
        os.sched_setscheduler(0, scheduling[0], os.sched_param(scheduling[1]))


@contextmanager
def thread_scheduled_as(scheduling: Scheduling | None):
    """Run the block on ``scheduling`` (a thread started in it keeps it), then go back; None: as it is."""
    if scheduling is None:
        yield
        return
    before = thread_scheduling()
    set_thread_scheduling(scheduling)
    try:
        yield
    finally:
        set_thread_scheduling(before)


def normal_scheduling() -> None:
    """Put this thread back on the normal scheduler. Run as root, SVT-AV1 (LeRobot's default video encoder)
    leaves the thread that encoded a video in SCHED_FIFO at priority 99; a process it starts afterwards
    (lerobot-train, lerobot-eval and their workers) inherits that and takes the cores from everything else."""
    if hasattr(os, "SCHED_OTHER"):
        set_thread_scheduling((os.SCHED_OTHER, 0))


def save_episode(dataset) -> None:
    """``dataset.save_episode()`` of a LeRobotDataset (which encodes the episode's videos), then
    ``normal_scheduling()``."""
    dataset.save_episode()
    normal_scheduling()


def finalize(dataset) -> None:
    """``dataset.finalize()`` (which encodes what is left to encode), then ``normal_scheduling()``."""
    dataset.finalize()
    normal_scheduling()


def quiet_dataset_writes() -> None:
    """One progress bar per job, not one per dataset write: LeRobot's parquet reader turns ``datasets``'
    "Map:" bars back on after every read (``SuppressProgressBars.__exit__``), so pin them off for this
    process, and keep libav from printing a line per encoded video (x264 statistics, "moov atom")."""
    import importlib
    import warnings

    import av
    import datasets

    datasets.disable_progress_bars()
    # The module (``datasets.utils.tqdm`` as an attribute is the tqdm class): its flag is what
    # enable_progress_bars() defers to.
    importlib.import_module("datasets.utils.tqdm").HF_DATASETS_DISABLE_PROGRESS_BARS = True
    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    av.logging.set_level(av.logging.ERROR)
    # LeRobot's encoder restores libav's own callback after every video: give that one the level too.
    av.logging.set_libav_level(av.logging.ERROR)
