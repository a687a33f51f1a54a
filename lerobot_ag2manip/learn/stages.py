"""Which stages of a run are done, and with what settings: ``<output_dir>/state/<stage>.json``.

A stage is skipped when its record says ``done`` with the same settings; continued (from its own
checkpoint) when the record says ``running`` with the same settings, or when only a budget changed;
otherwise started afresh, its old output removed. Every stage's settings include the previous stage's
key, so changing one stage reruns it and everything after it, and nothing downstream is read stale.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_ag2manip.errors import Ag2ManipError
from lerobot_ag2manip.fileio import write_file


class StageError(Ag2ManipError):
    """A stage ran but its result cannot feed the next one (e.g. a proxy that never succeeded)."""


def settings_key(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass
class Stage:
    """One stage's record: ``status`` is ``fresh`` (nothing usable), ``running`` (interrupted: continue)
    or ``done`` (skip)."""

    name: str
    settings: dict
    key: str
    status: str = "fresh"
    result: dict = field(default_factory=dict)
    wall_s: float = 0.0
    runs: int = 0


def _without(settings: dict, names: tuple[str, ...]) -> dict:
    return {k: v for k, v in settings.items() if k not in names}


class StageBook:
    """The records of one run directory."""

    def __init__(self, output_dir: Path):
        self.dir = Path(output_dir) / "state"

    def open(self, name: str, settings: dict, outputs: list[Path], budgets: tuple[str, ...] = ()) -> Stage:
        """This stage's record for ``settings``; a record made with other settings is dropped and the
        stage's ``outputs`` are removed — unless only ``budgets`` differ (how long PPO may run, how many
        episodes to collect): then the stage is continued from its own checkpoint under the new budget (its
        key still changes, so the stages after it are redone)."""
        key = settings_key(settings)
        path = self.dir / f"{name}.json"
        if path.is_file():
            record = json.loads(path.read_text())
            new = json.loads(json.dumps(settings, default=str))  # as the record holds it
            same = record["key"] == key
            if same or (budgets and _without(record["settings"], budgets) == _without(new, budgets)):
                status = record["status"] if same else "running"
                return Stage(name, settings, key, status, record["result"], record["wall_s"], record["runs"])
        for output in outputs:
            if output.is_dir():
                shutil.rmtree(output)
            elif output.exists():
                output.unlink()
        return Stage(name, settings, key)

    def save(self, stage: Stage) -> None:
        record = {
            "name": stage.name,
            "key": stage.key,
            "status": stage.status,
            "settings": stage.settings,
            "result": stage.result,
            "wall_s": round(stage.wall_s, 2),
            "runs": stage.runs,
        }
        text = json.dumps(record, indent=2, default=str)
        write_file(self.dir / f"{stage.name}.json", lambda tmp: tmp.write_text(text))

    def run(self, stage: Stage, work) -> dict:
        """``work(resume: bool) -> result``, recorded: ``running`` before, ``done`` after; the wall time of
        every attempt (interrupted ones too, as far as Python sees them) adds up."""
        resume = stage.status == "running"
        stage.status, stage.runs = "running", stage.runs + 1
        self.save(stage)
        started = time.perf_counter()
        try:
            stage.result = work(resume)
            stage.status = "done"
        finally:
            stage.wall_s += time.perf_counter() - started
            self.save(stage)
        return stage.result
