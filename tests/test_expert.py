"""Scripted experts solve every task; the suboptimal variants degrade them in the ways they promise."""

import numpy as np
import pytest

from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert
from lerobot_ag2manip.sim.scripted.plan import (
    FAILING_MODES,
    SUCCEEDING_MODES,
    applicable_modes,
    parse_suboptimal,
    run_expert_episode,
)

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


@pytest.mark.parametrize("task", TASKS)
def test_failing_variants_move_the_object_and_fail(task):
    """Each failing variant that applies moves the object (undo: then moves it back) and ends, unsolved,
    when its plan ends."""
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    try:
        modes = applicable_modes(env.task_spec, FAILING_MODES)
        assert modes == (FAILING_MODES if task == "PickBag" else ("stop_short", "let_go"))
        for mode in modes:
            expert = ScriptedExpert(env, suboptimal=mode)
            env.reset(seed=3)
            expert.reset(3)
            start = env.objects.task_space(env.data)
            moved, solved = [], False
            for _ in range(env.task_spec.episode_steps):
                solved = env.step(expert.act())[2]
                moved.append(np.abs(env.objects.task_space(env.data) - start).max())
                if solved or expert.done:
                    break
            assert not solved and expert.done, (mode, len(moved))
            assert max(moved) > 0.02, (mode, max(moved))  # metres or radians: the object did move
            if mode == "undo":
                assert moved[-1] < 0.8 * max(moved), (moved[-1], max(moved))
    finally:
        env.close()


def test_parse_suboptimal():
    assert parse_suboptimal("all") == SUCCEEDING_MODES  # as before the failing modes existed
    assert parse_suboptimal("failing,pause") == (*FAILING_MODES, "pause")
    assert parse_suboptimal("pause, noise") == ("pause", "noise")
    assert parse_suboptimal(None) == ()
    with pytest.raises(ValueError, match="unknown suboptimal mode 'wobble'"):
        parse_suboptimal("pause,wobble")
