"""Render docs/tasks.png: each task's start state from the three cameras, and its solved state with the
agent visible and hidden (what the goal images look like). ``hand`` renders the human-hand stand-in instead,
mid-task, to docs/tasks_hand.png.

    MUJOCO_GL=egl .venv/bin/python tools/render_tasks.py [hand]
"""

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted import scripted_agent
from lerobot_ag2manip.sim.scripted.plan import run_expert_episode
from lerobot_ag2manip.sim.tasks import task_names

SIZE = 160


def main(embodiment: str = "fr3") -> None:
    output = Path("docs/tasks.png" if embodiment == "fr3" else f"docs/tasks_{embodiment}.png")
    rows = []
    for task in task_names():
        env = Ag2ManipEnv(
            task, cameras="front,left,right", image_height=SIZE, image_width=SIZE, embodiment=embodiment
        )
        agent = scripted_agent(env)
        if embodiment == "fr3":
            env.reset(seed=0)
        else:  # the hand starts out of the way: show it halfway through the task instead
            run_expert_episode(env, agent, seed=0, max_steps=env.task_spec.episode_steps // 3)
        start = [env.renderer.rgb(env.data, cam) for cam in env.cameras]
        assert run_expert_episode(env, agent, seed=0)["success"]
        solved = [env.renderer.rgb(env.data, "left"), env.renderer.rgb(env.data, "left", hide_agent=True)]
        env.close()
        row = Image.fromarray(np.concatenate(start + solved, axis=1))
        ImageDraw.Draw(row).text((4, 4), task, fill=(255, 255, 255))
        rows.append(np.asarray(row))
    header = Image.new("RGB", (SIZE * 5, 16), (30, 30, 30))
    moment = "start" if embodiment == "fr3" else "reaching"
    for i, label in enumerate(
        [f"{moment}: front", f"{moment}: left", f"{moment}: right", "solved", "solved, agent hidden"]
    ):
        ImageDraw.Draw(header).text((SIZE * i + 4, 2), label, fill=(230, 230, 230))
    output.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate([np.asarray(header)] + rows, axis=0)).save(output)
    print(f"wrote {output}")


if __name__ == "__main__":
    main(*sys.argv[1:])
