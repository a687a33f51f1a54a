"""``ag2manip-check-task``: is a task file of one's own ready for ``ag2manip-learn``? Checks it in under a
minute, before any training, and says what is wrong in one line per check.

ag2manip-check-task --task_file=my_task.yaml [--seeds=5]

Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from lerobot_ag2manip.learn.task_check import check_task_file
from lerobot_ag2manip.scripts import console_script, parse_flags


@dataclass
class CheckTaskConfig:
    """Attributes:
    task_file: the task's YAML (its MJCF beside it, as for ``ag2manip-learn --task_file``).
    seeds: reset seeds whose start states must all be unsolved.
    """

    task_file: Path | None = None
    seeds: int = 5

    def __post_init__(self):
        if self.task_file is None:
            raise ValueError("task_file: expected the path of a task YAML")
        if self.seeds < 1:
            raise ValueError(f"seeds={self.seeds}: expected >= 1")


@console_script("ag2manip-check-task")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    cfg = parse_flags(CheckTaskConfig)
    checks = check_task_file(cfg.task_file, cfg.seeds)
    for check in checks:
        print(check.line())
    sys.exit(0 if all(check.ok for check in checks) else 1)


if __name__ == "__main__":
    main()
