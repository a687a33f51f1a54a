"""``ag2manip-retarget``: a trained proxy skill -> checked FR3 episodes -> a LeRobotDataset (Sec. III-D).

ag2manip-retarget --input=outputs/proxy/PushDrawer-front-0 --episodes=20 --output_dir=data/push_drawer_fr3
ag2manip-retarget --input=outputs/proxy/PushDrawer-front-0/proxy_trajectory.npz --output_dir=data/one

The dataset is laid out like an ``ag2manip-record`` FR3 recording (successful episodes only unless
--keep_failures=true); summary.json says how many proxy rollouts succeeded, how many the FR3 reproduced, why
the others failed, the IK errors and the wall time per stage. --resume=true continues an interrupted run.
"""

from __future__ import annotations

import json
import logging

from lerobot_ag2manip.retarget.pipeline import RetargetConfig, retarget
from lerobot_ag2manip.scripts import console_script, parse_flags


@console_script("ag2manip-retarget")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    summary = retarget(parse_flags(RetargetConfig))
    keys = (
        "task",
        "attempts_total",
        "proxy_success_rate",
        "retargeted_success_rate",
        "loss_points",
        "failure_reasons",
        "episodes",
        "root",
    )
    print(json.dumps({k: summary[k] for k in keys}))


if __name__ == "__main__":
    main()
