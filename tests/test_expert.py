"""Scripted experts solve every task; the suboptimal variants degrade them in the ways they promise."""

import pytest

from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.expert import SUBOPTIMAL_MODES, ScriptedExpert, parse_suboptimal, run_expert_episode

TASKS = ["PushDrawer", "CloseCabinet", "PickBag", "MoveBasket"]


@pytest.mark.parametrize("task", TASKS)
def test_expert_succeeds_on_several_seeds(task):
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    expert = ScriptedExpert(env)
    try:
        results = [run_expert_episode(env, expert, seed) for seed in (0, 11, 23)]
    finally:
        env.close()
    assert all(r["success"] for r in results), results


@pytest.mark.parametrize("task", ["PushDrawer", "PickBag"])
def test_suboptimal_expert_is_slower(task):
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    try:
        clean = run_expert_episode(env, ScriptedExpert(env), seed=5)
        slow = run_expert_episode(env, ScriptedExpert(env, suboptimal="detour,pause,failed_grasp"), seed=5)
    finally:
        env.close()
    assert clean["success"]
    assert slow["steps"] > clean["steps"] + 20


def test_parse_suboptimal():
    assert parse_suboptimal("all") == SUBOPTIMAL_MODES
    assert parse_suboptimal("pause, noise") == ("pause", "noise")
    assert parse_suboptimal(None) == ()
    with pytest.raises(ValueError, match="unknown suboptimal mode 'wobble'"):
        parse_suboptimal("pause,wobble")
