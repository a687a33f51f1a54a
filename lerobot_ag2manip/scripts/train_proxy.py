"""``ag2manip-train-proxy``: learn a skill from one goal image with the proxy agent and PPO (Sec. III-C).

ag2manip-train-proxy --task=PushDrawer --camera=front --seed=0 --encoder.path=outputs/encoder/encoder \
  --output_dir=outputs/proxy/PushDrawer-front-0

Writes policy.zip (+ vecnormalize.pkl), proxy_trajectory.npz (the best successful evaluation rollout: the
input of retargeting), rollout.mp4, reward_curve.png, grasps.png, goal.png, history.json and summary.json.
A rerun with the same --output_dir resumes from its checkpoint.
"""

from __future__ import annotations

import json
import logging

from lerobot_ag2manip.proxy.config import TrainProxyConfig
from lerobot_ag2manip.proxy.train import train_proxy
from lerobot_ag2manip.scripts import console_script, parse_flags


@console_script("ag2manip-train-proxy")
def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    summary = train_proxy(parse_flags(TrainProxyConfig))
    keys = ("task", "camera", "seed", "reward", "eval_success_rate", "steps", "wall_s", "steps_per_s")
    print(json.dumps({k: summary[k] for k in keys}))


if __name__ == "__main__":
    main()
