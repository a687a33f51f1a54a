"""Retargeting proxy trajectories to the FR3: the plan, the execution check in the FR3 env, the dataset it
writes, its bad inputs, and (slow) the whole path from a trained proxy policy to lerobot-train and
lerobot-replay on franky-sim."""

import json
import os
import shutil
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli import run_cli

from lerobot_ag2manip.geometry import Pose
from lerobot_ag2manip.proxy.config import TrainProxyConfig
from lerobot_ag2manip.proxy.env import INTERACTION, ProxyEnv, ProxySettings
from lerobot_ag2manip.proxy.scripted import ScriptedProxy, scripted_trajectory
from lerobot_ag2manip.proxy.train import train_proxy
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory, record_rollout
from lerobot_ag2manip.retarget.execute import ExecutionCheck, plan_and_check
from lerobot_ag2manip.retarget.pipeline import RetargetConfig, plan_for, retarget
from lerobot_ag2manip.retarget.planner import (
    PLACE_TOLERANCE,
    Candidate,
    HoldRecord,
    Retargeter,
    RetargetSettings,
    rank,
    turned_about_jaw,
)
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, fr3_arm_limits
from lerobot_ag2manip.sim.scripted.fr3 import MAX_JOINT_SPEED
from lerobot_ag2manip.sim.tasks import register_task_file

TASKS = ["PushDrawer", "CloseCabinet", "PickBag", "MoveBasket"]
SEED = 11


@pytest.fixture(scope="module")
def cache(run_cache):
    return run_cache / "grasps"


@pytest.fixture(scope="module")
def trajectories(cache):
    """A scripted (state-based) proxy trajectory of every task."""
    out = {}
    for task in TASKS:
        env = ProxyEnv(task, cache_dir=cache, render_reward=False)
        out[task] = scripted_trajectory(env, SEED)
        env.close()
        assert out[task].success, task
    return out


def _fr3_env(task):
    return Ag2ManipEnv(task, obs_type="agent_pos", action_bounds="clip")


@pytest.mark.parametrize("task", TASKS)
def test_scripted_proxy_trajectory_retargeted_succeeds_on_the_fr3(task, trajectories):
    trajectory = trajectories[task]
    plan, report = plan_for(trajectory)
    assert report["success"], (task, report["reason"], plan.summary())
    assert not plan.unreachable and not report["collisions"] and report["clamped_actions"] == 0
    # Only a free body's grasp pays for its approach's tilt (a drawer's or a door's handle is where it is).
    free = task in ("PickBag", "MoveBasket")
    assert all(c.tilt_rad == 0 for c in plan.candidates) != free
    assert (plan.object_target is None) != free and not plan.place_offset.any()  # set down where planned
    # Joint limits and the recorder's speed cap hold on every step, from the start pose on.
    low, high = fr3_arm_limits()
    q = plan.actions[:, :7]
    assert np.all(q >= low - 1e-9) and np.all(q <= high + 1e-9)
    env = _fr3_env(task)
    env.reset(seed=trajectory.seed)
    start = env.agent_pos()[:7]
    steps = np.abs(np.diff(np.vstack([start, q]), axis=0))
    assert steps.max() <= MAX_JOINT_SPEED * env.control_dt + 1e-6
    assert np.all((plan.actions[:, 7] >= 0) & (plan.actions[:, 7] <= 0.08))
    # While held, the TCP keeps its pose in the object's frame: in the plan (the IK model follows the
    # recorded object path) within the lag tolerance at every waypoint, and in the physics within 3 cm.
    held = slice(plan.segment("follow")[0], plan.segment("hold")[1])
    assert plan.waypoint[held].sum() >= plan.segment("follow")[1] - plan.segment("follow")[0] - 20
    assert plan.position_error[held][plan.waypoint[held]].max() <= RetargetSettings().lag_tolerance
    assert report["max_slip_m"] <= 0.03
    env.close()


def test_the_fr3_lets_go_where_the_proxy_did(cache):
    """A proxy trajectory with a release (here on PushDrawer, whose predicate needs none) is followed up to
    the last held row; then the FR3 opens and backs off, and the drawer still ends closed. The same rows
    without the release keep the drawer held to the end."""
    env = ProxyEnv(
        "PushDrawer", cache_dir=cache, render_reward=False, settings=ProxySettings(release_steps=4)
    )
    policy = ScriptedProxy()

    def let_go_once_shut(_):
        action = policy.act(env)
        return np.append(action[:3], 1.0 if env.phase == INTERACTION and env.is_success else -1.0)

    trajectory = record_rollout(env, let_go_once_shut, SEED)
    env.close()
    assert trajectory.success and trajectory.release_row is not None
    assert trajectory.release_row < trajectory.steps - 10
    held = replace(trajectory, phase=np.minimum(trajectory.phase, INTERACTION))
    plans = {}
    for name, rows in (("released", trajectory), ("held", held)):
        plan, report = plan_for(rows)
        assert report["success"], (name, report["reason"], plan.summary())
        plans[name] = plan
    assert [name for name, _, _ in plans["released"].segments][-3:] == ["hold", "release", "retreat"]
    assert plans["released"].release and plans["released"].actions[-1, 7] == pytest.approx(GRIPPER_MAX_WIDTH)
    assert [name for name, _, _ in plans["held"].segments][-1] == "hold" and not plans["held"].release
    follow = {name: np.subtract(*plan.segment("follow")[::-1]) for name, plan in plans.items()}
    assert follow["released"] <= follow["held"], follow


def test_a_plan_timed_within_an_acceleration_limit_keeps_it_and_still_succeeds(trajectories):
    trajectory, limit = trajectories["CloseCabinet"], 7.0  # the task whose plan it slows the most
    untimed, _ = plan_for(trajectory)
    plan, report = plan_for(trajectory, RetargetSettings(max_joint_acceleration=limit))
    assert report["success"], (report["reason"], plan.summary())
    env = _fr3_env("CloseCabinet")
    env.reset(seed=trajectory.seed)
    joints = np.vstack([env.agent_pos()[:7], plan.actions[:, :7]])
    dt = env.control_dt
    env.close()
    rest = np.zeros((1, 7))
    acceleration = np.abs(np.diff(np.vstack([rest, np.diff(joints, axis=0) / dt, rest]), axis=0)) / dt
    assert acceleration.max() <= limit + 1e-6
    assert len(untimed.actions) < len(plan.actions) <= 2 * len(untimed.actions)
    # The same motion, stage by stage: segments in order and covering every tick, the last pose the same.
    assert [name for name, _, _ in plan.segments] == [name for name, _, _ in untimed.segments]
    bounds = [(first, end) for _, first, end in plan.segments]
    assert bounds[0][0] == 0 and bounds[-1][1] == len(plan.actions)
    assert all(end == first for (_, end), (first, _) in zip(bounds, bounds[1:], strict=False))
    assert np.allclose(plan.actions[-1], untimed.actions[-1], atol=1e-6)


@pytest.mark.parametrize("task", ["PushDrawer", "CloseCabinet"])
def test_doors_and_drawers_can_be_pushed_with_closed_fingers(task, trajectories):
    plan, report = plan_for(trajectories[task], RetargetSettings(holds=("push",)))
    assert plan.mode == "push" and np.all(plan.actions[plan.segment("descend")[0] :, 7] == 0.0)
    assert report["success"], report["reason"]


def test_fr3_scene_starts_from_the_proxy_rollouts_object_state(trajectories):
    for task, trajectory in trajectories.items():
        env = _fr3_env(task)
        env.reset(seed=trajectory.seed)
        bodies = [env.model.body(name).id for name in trajectory.body_names]
        np.testing.assert_allclose(env.data.xpos[bodies], trajectory.body_pos[0], atol=1e-9)
        env.reset(seed=trajectory.seed + 1)
        with pytest.raises(ValueError, match="expected the env reset with the trajectory's seed"):
            Retargeter(env).plan(trajectory)
        env.close()


def test_grasp_choice_follows_the_whole_path(trajectories):
    """The chosen grasp is the cheapest reachable candidate of the held body, not necessarily the proxy's."""
    trajectory = trajectories["PickBag"]
    plan, _ = plan_for(trajectory)
    assert plan.candidates and all(c.reachable for c in plan.candidates)
    settings = RetargetSettings()
    chosen = next(c for c in plan.candidates if c.hold == plan.hold)
    assert chosen.cost(settings) == min(c.cost(settings) for c in plan.candidates)
    assert trajectory.grasps[plan.grasp].body == plan.held_body == trajectory.grasps[plan.proxy_grasp].body


def test_candidates_near_home_and_held_as_before_are_preferred():
    near = Candidate(0, False, "grasp", 0.003, 0.0, 1.0, 0.0, 0.0, 4.0, 0.0, True)
    far = replace(near, grasp=1, max_position_error=0.001, home_distance_rad=6.0)  # 2 mm better, 2 rad away
    settings = RetargetSettings()
    assert near.cost(settings) < far.cost(settings)
    by_error_only = replace(settings, home_posture_cost=0.0)
    assert near.cost(by_error_only) > far.cost(by_error_only)
    flipped = replace(near, flipped=True, max_position_error=0.002)  # a symmetric near-tie
    assert flipped.cost(settings) < near.cost(settings)
    history = HoldRecord()
    history.add(near.hold, [], True, None)
    assert flipped.cost(settings, history) > near.cost(settings, history)
    with pytest.raises(ValueError, match="same_hold_cost"):
        RetargetSettings(same_hold_cost=-1.0)


def test_a_free_object_is_held_from_above_unless_the_ik_says_otherwise():
    """PushBlock's case: a side grasp 1 rad off vertical with 5 mm less IK error loses to a top grasp at the
    default tilt cost (20 mm/rad), and wins without it; 40 mm more IK error outweighs the tilt."""
    top = Candidate(0, False, "grasp", 0.006, 0.0, 1.0, 0.0, 0.0, 4.0, 0.0, True)
    side = replace(top, grasp=1, max_position_error=0.001, tilt_rad=1.0)
    settings = RetargetSettings()
    assert top.cost(settings) < side.cost(settings)
    assert top.cost(replace(settings, tilt_cost=0.0)) > side.cost(replace(settings, tilt_cost=0.0))
    assert replace(top, max_position_error=0.041).cost(settings) > side.cost(settings)
    with pytest.raises(ValueError, match="tilt_cost"):
        RetargetSettings(tilt_cost=-1.0)


def test_a_block_set_down_short_of_where_the_proxy_left_it_is_carried_on(cache):
    """Scripted PushBlock seed 2: the FR3 sets the block down about 1 cm short of where the proxy left it,
    outside the 4 cm zone, and times out; planned again with the miss added to its path, it succeeds."""
    spec = register_task_file(Path(__file__).parent.parent / "examples" / "tasks" / "push_block.yaml")
    proxy = ProxyEnv(spec.name, cache_dir=cache, render_reward=False)
    trajectory = scripted_trajectory(proxy, 2)
    proxy.close()
    assert trajectory.success
    short, report = plan_for(trajectory, RetargetSettings(place_corrections=0))
    miss = np.linalg.norm((short.object_target - report["object_path"][-1])[:2])
    assert report["reason"] == "timeout" and miss > 2 * PLACE_TOLERANCE, (report["reason"], miss)
    assert not short.place_offset.any()
    carried, report = plan_for(trajectory)
    assert report["success"], report["reason"]
    assert carried.grasp == short.grasp and 0.5 * miss < np.linalg.norm(carried.place_offset) < 2 * miss
    with pytest.raises(ValueError, match="place_corrections"):
        RetargetSettings(place_corrections=-1)


def test_episodes_of_a_symmetric_object_are_held_mostly_one_way(trajectories, cache):
    """PickBag's bag can be grasped either way round at near-equal IK error (the wrist 2.8 rad apart). Planned
    as ``retarget`` plans a dataset (the preferred hold is the most common so far), 4 of these 5 episodes
    hold it one way, where IK error alone splits them 3 / 2 (BENCHMARKS: 29 of 31 against 17 / 14)."""
    proxy = ProxyEnv("PickBag", cache_dir=cache, render_reward=False)
    env = _fr3_env("PickBag")
    episodes = [trajectories["PickBag"], *(scripted_trajectory(proxy, seed) for seed in range(4))]
    retargeter, holds, wrists = Retargeter(env), [], {}
    for trajectory in episodes:
        env.reset(seed=trajectory.seed)
        plan = retargeter.plan(trajectory)
        hold = plan.hold
        holds.append(hold)
        wrists.setdefault(hold, []).append(plan.actions[-1, 6])
        retargeter.history.add(hold, plan.slipped, True, None)
    proxy.close()
    env.close()
    usual, count = Counter(holds).most_common(1)[0]
    assert count >= 4, holds
    assert np.ptp(wrists[usual]) < 0.5, wrists  # one way of holding: one wrist angle at the end


def test_unreachable_waypoints_are_reported_not_raised(trajectories):
    trajectory = trajectories["PushDrawer"]
    moved = replace(trajectory, body_pos=trajectory.body_pos.copy())
    index = moved.body_names.index(trajectories["PushDrawer"].attached_grasp.body)
    attach = int(np.argmax(moved.phase > 0))
    moved.body_pos[attach + 3 :, index] += np.array([0.0, 0.0, 0.9])  # the drawer flies out of reach
    env = _fr3_env("PushDrawer")
    env.reset(seed=moved.seed)
    plan = Retargeter(env, RetargetSettings(screen_points=1)).plan(moved)  # screening sees only the start
    assert plan.unreachable
    first = plan.unreachable[0]
    assert first["segment"] == "follow" and first["distance_m"] > RetargetSettings().reach_tolerance
    follow = plan.segment("follow")
    assert follow[0] <= first["step"] < follow[1]

    report = ExecutionCheck(env).run(plan, moved.seed)
    assert not report.success and report.reason == "unreachable"
    env.close()


def test_grasps_all_out_of_reach_is_one_clear_error(trajectories, tmp_path):
    trajectory = trajectories["PickBag"]
    far = replace(
        trajectory, grasps=[replace(g, pos_local=[p + 1.5 for p in g.pos_local]) for g in trajectory.grasps]
    )
    path = far.save(tmp_path / "far.npz")
    with pytest.raises(ValueError, match="within the FR3's reach"):
        retarget(RetargetConfig(input=path, output_dir=tmp_path / "out", video=False))
    assert not (tmp_path / "out").exists() and not (tmp_path / ".out.partial").exists()


def test_bad_inputs_name_the_input(trajectories, tmp_path):
    path = trajectories["PushDrawer"].save(tmp_path / "push.npz")
    with pytest.raises(ValueError, match="is a PushDrawer trajectory: expected --task=PickBag"):
        retarget(RetargetConfig(input=path, task="PickBag", output_dir=tmp_path / "a"))
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    header = json.loads(str(arrays.pop("header")))
    np.savez(tmp_path / "old.npz", header=np.array(json.dumps({**header, "version": 0})), **arrays)
    with pytest.raises(ValueError, match="old.npz has version 0: expected 1"):
        retarget(RetargetConfig(input=tmp_path / "old.npz", output_dir=tmp_path / "v"))
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="corrupt.npz is not a readable trajectory file"):
        retarget(RetargetConfig(input=corrupt, output_dir=tmp_path / "b"))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        retarget(RetargetConfig(input=tmp_path / "missing.npz", output_dir=tmp_path / "c"))
    with pytest.raises(ValueError, match="needs a proxy run directory"):
        retarget(RetargetConfig(input=path, episodes=5, output_dir=tmp_path / "d"))
    with pytest.raises(FileNotFoundError, match="lacks policy.zip"):
        retarget(RetargetConfig(input=tmp_path, output_dir=tmp_path / "e"))
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    with pytest.raises(FileExistsError, match="exists and is not empty"):
        retarget(RetargetConfig(input=path, output_dir=tmp_path / "taken"))
    with pytest.raises(ValueError, match="--episodes=0"):
        RetargetConfig(episodes=0)
    for name, value in [("approach_speed", 0.0), ("hold_s", -1.0), ("candidates", 0), ("holds", ("pull",))]:
        with pytest.raises(ValueError, match=name):
            RetargetSettings(**{name: value})


def test_pose_algebra():
    a = Pose.from_quat([0.1, 0.2, 0.3], [np.cos(0.4), 0.0, np.sin(0.4), 0.0])
    b = Pose.from_quat([-0.3, 0.0, 0.5], [np.cos(0.2), np.sin(0.2), 0.0, 0.0])
    identity = a @ a.inverse()
    np.testing.assert_allclose(identity.pos, 0.0, atol=1e-12)
    np.testing.assert_allclose(identity.rot, np.eye(3), atol=1e-12)
    np.testing.assert_allclose((a @ b).pos, a.pos + a.rot @ b.pos)


def test_trajectory_file_becomes_a_recording_like_ag2manip_record(trajectories, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ag2manip.datasets.recorder import dataset_features, load_agent_masks

    trajectory = trajectories["PickBag"]
    path = trajectory.save(tmp_path / "bag.npz")
    out = tmp_path / "bag_fr3"
    small = dict(cameras="front", image_height=48, image_width=64)
    summary = retarget(RetargetConfig(input=path, output_dir=out, video_size=96, **small))
    assert summary["attempts_total"] == 1 and summary["retargeted_successes"] == 1
    assert summary["loss_points"] == 0.0 and summary["episodes"] == 1
    assert set(summary["wall_s"]) >= {"total", "proxy", "plan", "check", "record"}
    dataset = LeRobotDataset("local/ag2manip_PickBag_retargeted", root=out)
    expected = dataset_features(["front"], 48, 64)
    for key, feature in expected.items():
        assert dataset.meta.features[key]["shape"] == tuple(feature["shape"]), key
        assert dataset.meta.features[key].get("names") == feature["names"], key
    assert dataset.meta.robot_type == "franka_fr3"
    frames = summary["episode_records"][0]["frames"]
    assert dataset.num_episodes == 1 and dataset.num_frames == frames
    # The episode ends at the check's first success (the default).
    attempt = summary["attempts"][0]
    assert frames == attempt["execution"]["steps"] < attempt["plan"]["steps"]
    item = dataset[0]
    assert item["task"] == "pick up the bag by its handle"
    assert load_agent_masks(out, 0)["front"].shape == (frames, 48, 64)
    for cam in ("front", "left", "right"):
        assert (out / "goal_images" / f"{cam}_agent_hidden.png").is_file()
    assert (out / "retarget.mp4").stat().st_size > 0 and (out / "object_path.png").is_file()
    assert ProxyTrajectory.load(out / "proxy_trajectories" / "attempt_000000.npz").seed == trajectory.seed
    # The recorded actions are the plan's, and replaying them reproduces the recorded states.
    actions = np.stack([dataset[i]["action"].numpy() for i in range(frames)])
    env = _fr3_env("PickBag")
    env.reset(seed=trajectory.seed)
    for i in range(frames):
        np.testing.assert_allclose(dataset[i]["observation.state"].numpy(), env.agent_pos(), atol=1e-5)
        env.step(actions[i])
    assert env.is_success
    env.close()
    # With record_after_success the plan plays on past it, to its end while the predicate holds.
    whole = retarget(
        RetargetConfig(
            input=path,
            output_dir=tmp_path / "whole",
            video=False,
            masks=False,
            retarget=RetargetSettings(record_after_success=True),
            **small,
        )
    )
    assert whole["episode_records"][0]["frames"] == attempt["plan"]["steps"]
    # A dataset made before the setting existed ended there, and resumes only as such.
    previous = json.loads((out / "summary.json").read_text())
    previous["retarget"].pop("record_after_success")
    (out / "summary.json").write_text(json.dumps(previous))
    with pytest.raises(ValueError, match="record_after_success=False, not True"):
        after = RetargetSettings(record_after_success=True)
        retarget(
            RetargetConfig(input=path, output_dir=out, video_size=96, resume=True, retarget=after, **small)
        )


@pytest.fixture(scope="module")
def proxy_run(tmp_path_factory, cache):
    """A proxy policy trained on PushDrawer with the (fast, state-based) oracle reward."""
    out = tmp_path_factory.mktemp("proxy") / "run"
    os.environ["AG2MANIP_CACHE"] = str(cache.parent)
    try:
        summary = train_proxy(
            TrainProxyConfig(
                task="PushDrawer", reward="oracle", output_dir=out, total_steps=14400, eval_episodes=2
            )
        )
    finally:
        os.environ.pop("AG2MANIP_CACHE")
    assert summary["eval_success_rate"] > 0
    return out


@pytest.mark.slow
def test_trained_proxy_rollouts_to_a_dataset_that_resumes(proxy_run, tmp_path):
    """Rollouts of a trained policy, resumed attempt by attempt. (The dataset is written by the recorder
    ag2manip-record uses, test_trajectory_file_becomes_a_recording_like_ag2manip_record; lerobot-replay of
    such a recording on franky-sim: tests/test_franka_fr3.py; lerobot-train on it: tests/test_learn.py.)"""
    out = tmp_path / "fr3"
    settings = dict(cameras="front", image_height=48, image_width=64, video=False, keep_failures=True)
    retarget(RetargetConfig(input=proxy_run, output_dir=out, episodes=2, **settings))  # then the CLI resumes
    common = ["ag2manip-retarget", f"--input={proxy_run}", f"--output_dir={out}", "--cameras=front"]
    common += ["--image_height=48", "--image_width=64", "--video=false", "--keep_failures=true"]
    first = json.loads((out / "summary.json").read_text())
    assert first["attempts_total"] == 2
    del first["retarget"]["max_joint_acceleration"]  # as a dataset made before the setting existed
    (out / "summary.json").write_text(json.dumps(first))
    proc = run_cli([*common, "--episodes=3", "--resume=true"], tmp_path)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts_total"] == 3 and summary["attempts"][:2] == first["attempts"]
    assert [a["seed"] for a in summary["attempts"]] == [200_000, 200_001, 200_002]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["attempts_total"] == 3
    assert summary["proxy_successes"] >= 1 and summary["episodes"] == summary["proxy_successes"]
    loss = 100 * (summary["proxy_successes"] - summary["retargeted_successes"]) / 3
    assert summary["loss_points"] == pytest.approx(loss, abs=0.01)
    # The dataset is keyed by the proxy's content, not its path: a copied run resumes it, a changed one not.
    moved = tmp_path / "moved" / "proxy"
    shutil.copytree(proxy_run, moved)
    retarget(RetargetConfig(input=moved, output_dir=out, episodes=4, resume=True, **settings))
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["attempts_total"] == 4 and resumed["attempts"][:3] == summary["attempts"]
    assert resumed["input"] == str(moved.resolve())
    with open(moved / "vecnormalize.pkl", "ab") as f:  # other observation statistics: another policy
        f.write(b"\0")
    with pytest.raises(ValueError, match="was made with input_sha256="):
        retarget(RetargetConfig(input=moved, output_dir=out, episodes=5, resume=True, **settings))


def test_a_door_or_drawer_grasp_is_turned_only_where_it_touches(trajectories):
    """The open hand's clearance is measured at a door's or drawer's grasp (a free body's is not); each
    grasp is screened turned about its jaw axis only where the best hold keeps less than ``turn_below``,
    and, unpriced, a turned grasp is kept only with the full ``clearance``."""
    settings = RetargetSettings()
    plan, report = plan_for(trajectories["PushDrawer"], settings)  # its handle leaves room: nothing turned
    assert report["success"] and plan.turn_deg == 0 and not any(c.turn_deg for c in plan.candidates)
    assert all(c.clearance_m is not None and c.clearance_m <= settings.clearance for c in plan.candidates)
    chosen = next(c for c in plan.candidates if c.hold == plan.hold)
    assert chosen.clearance_m == settings.clearance and chosen.withdraw < 0.1  # it pushes into its fingers
    free, _ = plan_for(trajectories["PickBag"])
    assert all(c.clearance_m is None and c.withdraw == 0 for c in free.candidates)
    touchy = replace(settings, turn_below=2 * settings.clearance)  # every hold "touches": all are turned
    wide, _ = plan_for(trajectories["PushDrawer"], touchy)
    turned = [c for c in wide.candidates if c.turn_deg]
    assert turned and all(c.has_room(touchy) for c in turned) and wide.summary()["turn_deg"] == wide.turn_deg
    roomy = [c.has_room(touchy) for c in wide.candidates]
    assert roomy == sorted(roomy, reverse=True)  # the holds with room come first
    env = _fr3_env("PushDrawer")
    env.reset(seed=trajectories["PushDrawer"].seed)
    keeping = Retargeter(env, touchy)
    keeping.history.add(plan.hold, [], True, None)  # the dataset holds it so already, and can again
    kept = keeping.plan(trajectories["PushDrawer"])
    env.close()
    assert kept.hold == plan.hold and not any(c.turn_deg for c in kept.candidates)


def test_a_door_or_drawer_hold_that_slips_is_replanned_without_it_and_remembered(trajectories):
    settings, closing = RetargetSettings(), trajectories["PushDrawer"]
    # the drawer stops a third of the way: the FR3 times out holding it, and any motion in the fingers slips
    trajectory = replace(closing, body_pos=closing.body_pos.copy(), success_step=None)
    stop = int(np.argmax(closing.phase > 0)) + (closing.success_step - int(np.argmax(closing.phase > 0))) // 3
    trajectory.body_pos[stop:] = trajectory.body_pos[stop]
    env = _fr3_env("PushDrawer")
    env.reset(seed=trajectory.seed)
    retargeter = Retargeter(env, settings)
    strict = ExecutionCheck(env, slip_tolerance=1e-9)
    plan, report = plan_and_check(retargeter, strict, trajectory)
    usual = Retargeter(env, settings)
    usual.history.add(plan.slipped[0], [], True, None)
    env.reset(seed=trajectory.seed)
    kept, _ = plan_and_check(usual, strict, trajectory)
    env.close()
    assert kept.hold == plan.slipped[0] and not kept.slipped  # the dataset's own hold: not replanned
    assert report.reason == "grasp slipped" and len(plan.slipped) == settings.slip_replans
    assert len({plan.hold, *plan.slipped}) == settings.slip_replans + 1  # a new hold each time
    assert plan.summary()["slipped"] == [list(hold) for hold in plan.slipped]
    history = HoldRecord()
    history.add(plan.hold, plan.slipped, report.success, report.reason)
    history.add(plan.slipped[0], [], True, None)  # it held once, slipped once: not more often
    assert history.slipping() == {plan.hold, *plan.slipped[1:]} and history.usual() == plan.slipped[0]
    chosen = next(c for c in plan.candidates if c.hold == plan.hold)
    extra = chosen.cost(settings, history) - chosen.cost(settings)
    assert extra == pytest.approx(settings.slipped_hold_cost + settings.same_hold_cost)


def test_where_the_best_hold_touches_the_holds_with_room_come_first():
    settings = RetargetSettings()
    roomy = Candidate(0, False, "grasp", 0.008, 0.0, 1.0, 0.0, 0.0, 4.0, 0.0, True, settings.clearance)
    touching = replace(roomy, grasp=1, max_position_error=0.002, clearance_m=-0.0002)
    unreachable = replace(touching, grasp=2, reachable=False)
    assert touching.worth_turning(settings) and not roomy.worth_turning(settings)
    assert not replace(touching, clearance_m=0.003).worth_turning(settings)  # close, but not touching
    assert not replace(roomy, clearance_m=None).worth_turning(settings)  # a free body
    assert rank([roomy, touching, unreachable], settings) == [touching, roomy]  # by cost
    assert rank([roomy, touching, unreachable], settings, room_first=True) == [roomy, touching]
    # a turned hold that became the usual one keeps its place a few mm short; one that slips loses it
    turned = replace(touching, grasp=3, clearance_m=0.012, turn_deg=-30.0)
    history = HoldRecord()
    assert not turned.has_room(settings, history)
    history.add(turned.hold, [], True, None)
    history.add(roomy.hold, [], False, "grasp slipped")
    assert turned.has_room(settings, history) and roomy.hold in history.slipping()
    assert rank([roomy, touching, turned], settings, history, room_first=True) == [turned, touching, roomy]
    history.add(touching.hold, [], True, None)
    history.add(touching.hold, [], True, None)  # now the usual hold, but not a turned one
    assert not touching.has_room(settings, history)
    pulled = replace(roomy, withdraw=0.6)  # out of the fingers: worth turning only where that is priced
    assert not pulled.worth_turning(settings) and pulled.worth_turning(replace(settings, withdraw_cost=50.0))
    with pytest.raises(ValueError, match="turn_below"):
        RetargetSettings(turn_below=-0.001)


def test_a_hold_pays_for_the_clearance_it_lacks_and_for_a_path_out_of_its_fingers():
    settings = RetargetSettings(clearance_cost=2.0, withdraw_cost=50.0)
    clear = Candidate(0, False, "grasp", 0.003, 0.0, 1.0, 0.0, 0.0, 4.0, 0.0, True, settings.clearance)
    touching = replace(clear, clearance_m=0.0)
    shortfall = 1000 * settings.clearance * settings.clearance_cost
    assert touching.cost(settings) - clear.cost(settings) == pytest.approx(shortfall)
    assert replace(clear, clearance_m=2 * settings.clearance).cost(settings) == clear.cost(settings)
    pulled = replace(clear, withdraw=0.5)
    assert pulled.cost(settings) - clear.cost(settings) == pytest.approx(0.5 * settings.withdraw_cost)
    assert replace(clear, clearance_m=None).cost(settings) == clear.cost(settings)  # a free body
    assert touching.hold != replace(touching, turn_deg=30.0).hold
    for name in ("clearance", "clearance_cost", "withdraw_cost"):
        with pytest.raises(ValueError, match=name):
            RetargetSettings(**{name: -1.0})


def test_turning_a_grasp_about_its_jaw_keeps_its_contacts():
    tcp = Pose(np.array([0.5, 0.1, 0.2]), np.eye(3))
    turned = turned_about_jaw(tcp, 30.0)
    np.testing.assert_allclose(turned.pos, tcp.pos)
    np.testing.assert_allclose(turned.rot[:, 1], tcp.rot[:, 1], atol=1e-12)  # the jaw axis
    assert np.degrees(np.arccos(turned.rot[:, 2] @ tcp.rot[:, 2])) == pytest.approx(30.0)


def test_the_hands_clearance_from_the_scene():
    env = _fr3_env("PushDrawer")
    env.reset(seed=SEED)
    ik = Retargeter(env).ik
    ik.reset(env.data.qpos)
    near = ik.clearance(cutoff=1.0)  # the open hand at the start pose, above the table
    assert 0.05 < near < 1.0
    assert ik.clearance(cutoff=0.05) == 0.05  # farther than the cutoff
    everything = set(range(env.model.ngeom))
    assert ik.clearance(everything, cutoff=1.0) == 1.0  # nothing left to come near
    env.close()
