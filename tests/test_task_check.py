"""``ag2manip-check-task``: a task file of one's own checked before any training, on a valid task and on
tasks broken in each way the checks name."""

import os
import re
import subprocess
from pathlib import Path

import pytest
from cli import BIN
from own_task import write_own_task

from lerobot_ag2manip.learn.config import LearnConfig
from lerobot_ag2manip.learn.run import LearnInputError, LearnRun
from lerobot_ag2manip.learn.task_check import check_task_file
from lerobot_ag2manip.proxy.config import TrainProxyConfig
from lerobot_ag2manip.proxy.env import ProxySettings
from lerobot_ag2manip.sim.tasks import TaskSpec, get_task, register_task_file

NAMES = [
    "parses",
    "compiles",
    "renders",
    "start unsolved",
    "parts clear",
    "solved state",
    "goal differs",
    "grasps",
    "proxy can solve it",
]
# A plate on the table whose top is 2 mm above the drawer floor's underside (0.025 m), wherever it slides.
INTRUDER = '<geom name="intruder" type="box" size="0.3 0.3 0.005" pos="0.75 0 0.022"/>'
# Looks straight up into the sky with a 4 degree view.
BLIND_CAMERA = '<camera name="blind" pos="0.5 0 2" xyaxes="1 0 0 0 -1 0" fovy="4"/>'


def test_a_valid_task_passes_every_check(own_task, own_task_cache):
    """(The grasps it finds are cached where the end-to-end run of the same task, tests/test_learn.py, reads
    them.)"""
    checks = check_task_file(own_task, cache_dir=own_task_cache / "grasps")
    assert [c.name for c in checks] == NAMES
    assert all(c.ok for c in checks), [c.line() for c in checks]
    assert "drawer" in checks[-2].detail  # the grasps lie on the drawer


def test_the_scripted_proxy_is_checked_with_the_proxy_settings_learn_runs(
    own_task, own_task_cache, monkeypatch
):
    """Five steps are too few to reach the drawer, in the checker and in ag2manip-learn with the same flag."""
    short = ProxySettings(episode_steps=5)
    checks = check_task_file(own_task, seeds=1, cache_dir=own_task_cache / "grasps", proxy_settings=short)
    assert [c.ok for c in checks] == [True] * (len(NAMES) - 1) + [False]
    assert "within the proxy's 5 steps" in checks[-1].detail
    monkeypatch.setenv("AG2MANIP_CACHE", str(own_task_cache))
    config = LearnConfig(task_file=own_task, output_dir=own_task.parent / "short_run")
    config.proxy.agent = short
    with pytest.raises(LearnInputError, match="fails the check 'proxy can solve it'.*5 steps"):
        LearnRun(config)


EXAMPLES = sorted((Path(__file__).parent.parent / "examples" / "tasks").glob("*.yaml"))


@pytest.mark.parametrize("task_file", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_the_example_tasks_pass_every_check(task_file, tmp_path):
    """The README's examples of a task of one's own (each in the folder of its scene, which includes the
    shared table as plain ``workspace.xml``) stay valid."""
    checks = check_task_file(task_file, seeds=2, cache_dir=tmp_path)
    assert all(c.ok for c in checks) and len(checks) == len(NAMES), [c.line() for c in checks]


def _drawer_as_a_block(scene: str) -> str:
    """The drawer as one solid block, 26 x 33 x 15 cm: wider than the gripper opens in every direction."""
    start, end = scene.index('<geom name="drawer_front"'), scene.index("<!-- Pushing pose")
    block = (
        '<geom name="drawer_block" type="box" size="0.13 0.165 0.075" pos="-0.01 0 0" material="cab_drawer"/>'
    )
    return scene[:start] + block + scene[end:]


BROKEN = {
    "parses": (dict(success=None), "no success given"),
    "compiles": (dict(scene_edit=lambda s: s.replace("</worldbody>", "")), "with the FR3"),
    "renders": (
        dict(
            cameras=["front", "blind"],
            scene_edit=lambda s: s.replace("<worldbody>", "<worldbody>" + BLIND_CAMERA),
        ),
        r"\['blind'\] show a uniform picture",
    ),
    "start unsolved": (
        dict(success={"type": "joint_within", "joint": "drawer_slide", "target": 0.0, "tolerance": 0.5}),
        "seed 0 already satisfies",
    ),
    "parts clear": (
        dict(scene_edit=lambda s: s.replace("<worldbody>", "<worldbody>" + INTRUDER)),
        r"part 'drawer' starts inside another body \(drawer_floor 2\.0 mm into intruder",
    ),
    "solved state": (dict(solved={"joints": {"drawer_slide": 0.2}}), "does not satisfy"),
    "goal differs": (
        dict(
            start_joints={"drawer_slide": [0.0006, 0.0006]},
            success={"type": "joint_within", "joint": "drawer_slide", "target": 0.0, "tolerance": 0.0005},
        ),
        "looks like the start",
    ),
    "grasps": (dict(scene_edit=_drawer_as_a_block), "no interactable region found"),
    # 10 N against 2000 N s/m: 5 mm/s, 4 cm of the drawer's 20 in the proxy's 5 s.
    "proxy can solve it": (
        dict(
            scene_edit=lambda s: s.replace('damping="8" frictionloss="1"', 'damping="2000" frictionloss="1"')
        ),
        r"from none of the \d+ grasps does the scripted proxy .* \(best: \d+ % of the way\)",
    ),
}


@pytest.mark.parametrize("broken", list(BROKEN))
def test_a_broken_task_fails_its_check_in_one_line(broken, tmp_path):
    changes, message = BROKEN[broken]
    checks = check_task_file(write_own_task(tmp_path, **changes), cache_dir=tmp_path / "grasps")
    assert [c.name for c in checks] == NAMES[: NAMES.index(broken) + 1]
    assert all(c.ok for c in checks[:-1]) and not checks[-1].ok
    line = checks[-1].line()
    assert "\n" not in line and re.search(message, line), line


def test_the_command_and_ag2manip_learn_refuse_a_broken_task(tmp_path):
    broken = write_own_task(tmp_path, solved={"joints": {"drawer_slide": 0.2}})
    command = [str(BIN / "ag2manip-check-task"), f"--task_file={broken}", "--seeds=2"]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0].startswith("[ok] parses") and lines[-1].startswith("[FAIL] solved state")
    with pytest.raises(LearnInputError, match="fails the check 'solved state'.*ag2manip-check-task"):
        LearnRun(LearnConfig(task_file=broken, output_dir=tmp_path / "run"))


def test_a_task_names_the_camera_its_reward_sees_unless_the_run_names_another(tmp_path):
    assert {
        get_task(name).reward_camera for name in ("PushDrawer", "CloseCabinet", "PickBag", "MoveBasket")
    } == {"left"}
    assert LearnConfig().camera == "left" and TrainProxyConfig(reward="oracle").camera == "left"
    own = write_own_task(tmp_path, name="RightDrawer", reward_camera="right")
    assert LearnConfig(task_file=own).camera == "right"
    assert LearnConfig(task_file=own, camera="front").camera == "front"
    register_task_file(own)
    assert TrainProxyConfig(task="RightDrawer", reward="oracle").camera == "right"
    # A scene without a ``left`` camera: its first one.
    no_left = write_own_task(tmp_path, name="NoLeft", cameras=["right", "front"])
    assert TaskSpec.from_file(no_left).reward_camera == "right"
    with pytest.raises(ValueError, match=r"reward_camera='top': expected one of its cameras \('front',"):
        TaskSpec.from_file(write_own_task(tmp_path, name="Top", reward_camera="top"))
    # A task that does not load leaves the camera to LearnRun, which refuses the task in its own words.
    assert LearnConfig(task_file=tmp_path / "nowhere.yaml").camera is None
