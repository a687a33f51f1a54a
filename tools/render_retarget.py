"""Render docs/retarget.png: per task, the scripted proxy's rollout (sphere drawn) and its retargeted FR3
execution from the right camera, at the grasp and at the end: what ``ag2manip-retarget`` turns a proxy skill
into.

    MUJOCO_GL=egl .venv/bin/python tools/render_retarget.py
"""

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.scripted import scripted_trajectory
from lerobot_ag2manip.retarget.pictures import fr3_episode, proxy_frames
from lerobot_ag2manip.retarget.pipeline import plan_for
from lerobot_ag2manip.sim.tasks import task_names

SIZE, CAMERA, SEED = 192, "right", 3


def main() -> None:
    rows = []
    for task in task_names():
        env = ProxyEnv(task, render_reward=False)
        trajectory = scripted_trajectory(env, SEED)
        env.close()
        plan, report = plan_for(trajectory)
        proxy = proxy_frames(trajectory, CAMERA, SIZE)
        fr3, _ = fr3_episode(trajectory, plan, CAMERA, SIZE, 20, plan.held_body)
        attach = int(np.argmax(trajectory.phase > 0))
        grasped = min(plan.segment("close")[1], len(fr3) - 1)
        tiles = [proxy[attach], proxy[-1], fr3[grasped], fr3[-1]]
        labels = [
            "proxy: attach",
            "proxy: end",
            "FR3: grasped",
            "FR3: " + ("success" if report["success"] else "end"),
        ]
        row = Image.fromarray(np.concatenate(tiles, axis=1))
        draw = ImageDraw.Draw(row)
        for k, label in enumerate(labels):
            draw.text((k * SIZE + 4, 4), f"{task} - {label}" if k == 0 else label, fill=(255, 255, 255))
        rows.append(np.asarray(row))
    out = Path("docs/retarget.png")
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
