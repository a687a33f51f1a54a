"""The floating human hand: solves every task with its own motion, grasps without teleporting, refuses bad
actions, and records like the FR3 with agent masks that match the renderer's agent-hidden truth."""

import numpy as np
import pytest

from lerobot_ag2manip.datasets.recorder import load_agent_hidden, load_agent_masks, record
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert
from lerobot_ag2manip.sim.scripted.hand import HandScript
from lerobot_ag2manip.sim.scripted.plan import run_expert_episode
from lerobot_ag2manip.sim.tasks import task_names


def hand_env(task: str, **kwargs) -> Ag2ManipEnv:
    return Ag2ManipEnv(task, embodiment="hand", obs_type="agent_pos", **kwargs)


@pytest.mark.parametrize("task", task_names())
def test_hand_script_solves_every_task(task):
    env = hand_env(task)
    try:
        result = run_expert_episode(env, HandScript(env), seed=3)
    finally:
        env.close()
    assert result["success"], f"{task}: the hand did not solve it in {result['steps']} steps"
    assert "fr3_joint1" not in [env.model.joint(i).name for i in range(env.model.njnt)]


def _actions(env: Ag2ManipEnv, script: HandScript, seed: int, steps: int = 60) -> np.ndarray:
    env.reset(seed=seed)
    script.reset(seed)
    actions = []
    for _ in range(steps):
        actions.append(script.act())
        env.step(actions[-1])
    return np.stack(actions)


def test_hand_motion_is_seeded_and_varies_between_episodes():
    env = hand_env("PushDrawer")
    try:
        script = HandScript(env)
        first, again, other = _actions(env, script, 5), _actions(env, script, 5), _actions(env, script, 6)
    finally:
        env.close()
    np.testing.assert_array_equal(first, again)
    assert np.abs(first[:, :3] - other[:, :3]).max() > 0.02  # another speed, path and start


def test_grasp_welds_the_bag_where_it_is_and_lifts_it():
    env = hand_env("PickBag")
    bag = env.model.body("bag").id
    try:
        script = HandScript(env)
        env.reset(seed=0)
        script.reset(0)
        heights, jumps = [], []
        for _ in range(env.task_spec.episode_steps):
            before = env.data.xpos[bag].copy()
            _, _, terminated, _, _ = env.step(script.act())
            jumps.append(np.linalg.norm(env.data.xpos[bag] - before))
            heights.append(env.data.xpos[bag, 2])
            if terminated:
                break
    finally:
        env.close()
    assert terminated and heights[-1] - heights[0] > 0.1
    assert max(jumps) < 0.02  # 20 Hz steps of a hand that lifts at < 0.4 m/s: no teleport at the grasp


def test_agent_mask_is_exactly_what_hiding_the_hand_removes():
    env = Ag2ManipEnv("PickBag", cameras="front,right", image_height=64, image_width=64, embodiment="hand")
    try:
        script = HandScript(env)
        env.reset(seed=2)
        script.reset(2)
        for step in range(80):
            if step % 8 == 0:
                visible, hidden, masks = env.images(), env.images(hide_agent=True), env.agent_masks()
                for cam, mask in masks.items():
                    differs = (visible[cam] != hidden[cam]).any(axis=-1)
                    assert not (differs & ~mask).any()
                    assert (differs & mask).sum() >= 0.95 * mask.sum()
            env.step(script.act())
    finally:
        env.close()


def test_bad_hand_actions_and_wrong_drivers_are_refused():
    env = hand_env("PickBag")
    try:
        env.reset(seed=0)
        action = env.agent_pos().copy()
        action[3:7] = 0.0
        with pytest.raises(ValueError, match="expected a non-zero quaternion"):
            env.step(action)
        action = env.agent_pos().copy()
        action[0] = np.nan
        with pytest.raises(ValueError, match=r"action\[hand.x\]=nan"):
            env.step(action)
        with pytest.raises(ValueError, match="drives the 'fr3' embodiment, not 'hand'"):
            ScriptedExpert(env)
    finally:
        env.close()
    with pytest.raises(ValueError, match="unknown embodiment 'octopus'"):
        Ag2ManipEnv("PickBag", embodiment="octopus")


def test_hand_recording_has_masks_that_cover_exactly_what_the_agent_hidden_render_removes(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "hand"
    summary = record(
        "MoveBasket",
        1,
        root,
        cameras="front,left",
        image_height=64,
        image_width=64,
        agent_hidden=True,
        progress=False,
        embodiment="hand",
    )
    assert summary["successes"] == 1 and summary["embodiment"] == "hand"
    ds = LeRobotDataset("local/ag2manip_MoveBasket_hand", root=root)
    assert ds.meta.robot_type == "human_hand"
    assert ds.features["observation.state"]["names"][-1] == "hand.grip"
    masks, hidden = load_agent_masks(root, 0), load_agent_hidden(root, 0)
    for cam in ("front", "left"):
        visible = np.stack([ds[i][f"observation.images.{cam}"].numpy() for i in range(ds.num_frames)])
        error = np.abs(visible.transpose(0, 2, 3, 1) * 255 - hidden[cam]).mean(axis=-1)
        mask = masks[cam]
        assert mask.any(axis=(1, 2)).mean() > 0.5  # the hand is in view most of the time
        # The decoded video departs from the agent-free truth where the mask says the hand is, and only
        # by compression noise elsewhere.
        assert error[mask].mean() > 10 * error[~mask].mean()
    assert not (root / "images").exists()
