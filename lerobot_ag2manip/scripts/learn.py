"""``ag2manip-learn``: one command from a goal image to a trained, evaluated LeRobot policy.

ag2manip-learn --task=PushDrawer --output_dir=outputs/learn_push_drawer
ag2manip-learn --task=PickBag --goal_image=my_goal.png --camera=left --encoder.path=enc/ours/encoder \
  --output_dir=outputs/learn_pick_bag [--episodes=40] [--proxy.total_steps=54000] [--policy.steps=3000]
ag2manip-learn --task_file=my_task.yaml --output_dir=outputs/learn_my_task

Stages: goal image -> proxy skill (PPO) -> FR3 dataset (retargeting) -> agent-agnostic copy ->
ag2manip_awr (lerobot-train) -> lerobot-eval; then summary.json and report.html in --output_dir. A rerun
skips finished stages and continues an interrupted one.
"""

from __future__ import annotations

import json
import logging

from lerobot_ag2manip.learn.config import LearnConfig
from lerobot_ag2manip.learn.pipeline import learn
from lerobot_ag2manip.scripts import console_script, parse_flags


@console_script("ag2manip-learn")
def main() -> None:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    summary = learn(parse_flags(LearnConfig))
    keys = ("task", "camera", "success", "policy_pc_success", "checkpoint", "eval_info")
    print(json.dumps({k: summary[k] for k in keys} | {"wall_s": summary["wall_s"]["this_run"]}))


if __name__ == "__main__":
    main()
