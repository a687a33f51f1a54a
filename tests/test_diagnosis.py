"""Why an episode failed: the classifier on constructed traces, and on real episodes whose cause is known
(the scripted expert and its failing variants, an arm held still, an arm pressed into the table)."""

import json

import numpy as np
import pytest

from lerobot_ag2manip.geometry import Pose
from lerobot_ag2manip.sim.diagnosis import (
    CAUSES,
    Thresholds,
    classify,
    collided_with,
    dropped_by,
    summarize_failures,
)
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert


def _trace(progress, touch=None, force=None, height=None, gripper=None, width=None):
    n = len(progress)
    return {
        "progress": progress,
        "touch": [False] * n if touch is None else touch,
        "collision_force": [0.0] * n if force is None else force,
        "gripper_command": [0.0] * n if gripper is None else gripper,
        "gripper_width": [0.0] * n if width is None else width,
        "height": height,
    }


def test_each_cause_on_a_constructed_trace():
    ramp = list(np.linspace(0, 0.5, 20))
    touched = [False] * 5 + [True] * 15
    cases = {
        "never_reached": _trace([0.0] * 20),
        "wrong_contact": _trace([0.0] * 10 + [-0.2] * 10, touched),
        "stopped_short": _trace(ramp, touched),
        "timed_out_near_goal": _trace(list(np.linspace(0, 0.85, 20)), touched),
        "collided": _trace([0.0] * 20, force=[0.0] * 10 + [50.0] * 3 + [0.0] * 7),
        # lifted 5 cm, released at step 10, then falling 2 cm per step
        "dropped": _trace(
            [0.3] * 20,
            [True] * 10 + [False] * 10,
            height=[0.05] * 11 + list(np.maximum(0.0, 0.05 - 0.02 * np.arange(1, 10))),
        ),
    }
    assert set(cases) == set(CAUSES)
    for cause, trace in cases.items():
        assert classify(trace, success=False) == cause, cause
        assert classify(trace, success=True) is None
    # A contact shorter than collision_steps, or below the force, is not a collision.
    brushed = _trace([0.0] * 20, force=[0.0] * 10 + [50.0] * 2 + [0.0] * 8)
    assert classify(brushed, False) == "never_reached"
    assert classify(_trace([0.0] * 2, force=[50.0] * 2), False) == "never_reached"  # shorter than a collision
    assert classify(cases["collided"], False, Thresholds(collision_force=60.0)) == "never_reached"
    # The body pressed on: the one of most steps of the first collision (not a later, longer one).
    cases["collided"]["collision_body"] = [None] * 10 + ["box", "table", "table"] + [None] * 7
    assert collided_with(cases["collided"]) == "table"
    twice = _trace([0.0] * 20, force=[50.0] * 3 + [0.0] * 3 + [50.0] * 6 + [0.0] * 8)
    assert collided_with(twice) == "unknown"  # a record from before the bodies were traced
    twice["collision_body"] = ["lid"] * 3 + [None] * 3 + ["table"] * 6 + [None] * 8
    assert collided_with(twice) == "lid"
    # A free object set down (in contact) is not dropped.
    placed = _trace([0.3] * 20, [True] * 20, height=list(np.linspace(0.05, 0.0, 20)))
    assert classify(placed, False) == "stopped_short"


def test_a_drop_is_a_release_when_the_hand_was_commanded_open():
    """A handle 14 mm wide held until step 9, the fall at step 10: an action that asked for less than the
    measured width (a squeeze) there is a slip; one that asked for more, at the last contact or between it
    and the fall, is a release; one before the last contact is not."""
    held = [True] * 10 + [False] * 10
    height = [0.05] * 11 + list(np.maximum(0.0, 0.05 - 0.02 * np.arange(1, 10)))
    width = [0.014] * 20
    for gripper, how in (
        ([0.0] * 20, "slip"),
        ([0.0] * 9 + [0.017] * 11, "release"),
        ([0.0] * 10 + [0.02] + [0.0] * 9, "release"),
        ([0.0] * 5 + [0.08] + [0.0] * 14, "slip"),
        ([0.0] * 9 + [0.014] * 11, "slip"),
    ):
        trace = _trace([0.3] * 20, held, height=height, gripper=gripper, width=width)
        assert classify(trace, False) == "dropped" and dropped_by(trace) == how, gripper


def _run(env, seed, act, steps=None):
    obs, _ = env.reset(seed=seed)
    for _ in range(steps or env.task_spec.episode_steps):
        obs, _, terminated, _, _ = env.step(act(obs))
        if terminated:
            break
    env.reset(seed=seed + 1)  # the episode's record is written when the next one starts
    return json.loads((env.diagnosis_dir / f"episode_seed{seed}.json").read_text())


@pytest.mark.parametrize("task", ["PushDrawer", "PickBag"])
def test_real_episodes_get_their_known_cause(task, tmp_path):
    env = Ag2ManipEnv(task, obs_type="agent_pos", diagnosis_dir=tmp_path)
    try:

        def expert_run(seed, mode=None):
            expert = ScriptedExpert(env, suboptimal=mode)

            def act(obs):
                if env.tracer.steps == 0:
                    expert.reset(seed)
                return expert.act()

            return _run(env, seed, act)

        clean = expert_run(3)
        assert clean["success"] and clean["cause"] is None and clean["max_collision_force"] == 0.0
        assert clean["touched"] and clean["final_progress"] > 0.8
        assert expert_run(3, "stop_short")["cause"] == "stopped_short"
        let_go = expert_run(3, "let_go")
        assert let_go["cause"] == ("dropped" if task == "PickBag" else "stopped_short")
        assert let_go["dropped_by"] == ("release" if task == "PickBag" else None)
        assert len(let_go["trace"]["gripper_command"]) == let_go["steps"]
        still = _run(env, 3, lambda obs: obs["agent_pos"], steps=60)
        assert still["cause"] == "never_reached" and not still["touched"]

        # The hand driven down into the table, away from the object.
        expert = ScriptedExpert(env)
        tcp = env.embodiment.robot.tcp_site
        start = {}

        def press(obs):
            if env.tracer.steps == 0:
                expert.reset(3)
                start["pos"] = env.data.site_xpos[tcp].copy()
                start["rot"] = env.data.site_xmat[tcp].reshape(3, 3).copy()
            s = min(1.0, env.tracer.steps / 60)
            target = start["pos"] + s * (np.array([0.35, 0.3, -0.05]) - start["pos"])
            expert.ik.step(Pose(target, start["rot"]), env.control_dt)
            return np.append(expert.ik.arm_q, 0.0).astype(np.float32)

        pressed = _run(env, 3, press, steps=100)
        assert pressed["cause"] == "collided" and pressed["max_collision_force"] > 20.0
        assert pressed["collided_with"] == "ws_table"  # the workspace's table body
    finally:
        env.close()


def test_records_pictures_and_summary(tmp_path):
    env = Ag2ManipEnv("PushDrawer", cameras="left", image_height=32, image_width=32, diagnosis_dir=tmp_path)
    try:
        for seed in (5, 6):
            env.reset(seed=seed)
            for _ in range(20):
                env.step(env.agent_pos())
        env.reset()  # unseeded: not recorded
        env.step(env.agent_pos())
    finally:
        env.close()
    records = sorted(p.name for p in tmp_path.iterdir())
    assert records == [f"episode_seed{s}.{x}" for s in (5, 6) for x in ("json", "png")]
    from PIL import Image

    # A frame every 240 / 8 = 30 steps (the task's episode length), and the last: 2 frames of 20 steps.
    assert Image.open(tmp_path / "episode_seed5.png").size == (32 * 2, 32)
    summary = summarize_failures(tmp_path)
    assert summary["episodes"] == 2 and summary["failures"] == 2
    assert summary["causes"]["never_reached"] == 2 and summary["examples"]["never_reached"]["seed"] == 5
    assert summary["dropped_by"] == summary["collided_with"] == {}
    assert summarize_failures(tmp_path, [6])["episodes"] == 1
    with pytest.raises(FileNotFoundError, match=r"no diagnosis record for reset seeds \[7\]"):
        summarize_failures(tmp_path, [6, 7])


def test_the_report_says_how_the_dropped_objects_fell_and_what_the_colliding_arm_pressed_on():
    from lerobot_ag2manip.learn.report import failures_table

    failures = {
        "episodes": 10,
        "failures": 4,
        "causes": {cause: 0 for cause in CAUSES} | {"dropped": 3, "never_reached": 1, "collided": 2},
        "dropped_by": {"release": 2, "slip": 1},
        "collided_with": {"ws_table": 2},
        "examples": {"dropped": {"seed": 7, "picture": None}},
    }
    page = failures_table({"stages": {"eval": {"failures": failures}}}, str)
    assert "4 of 10 episodes failed" in page and "<td>3 (release 2, slip 1)</td>" in page
    assert "<td>2 (ws_table 2)</td>" in page
    assert "<td>1</td>" in page and "reset seed 7" in page
