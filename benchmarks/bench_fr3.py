"""Benchmark of the FR3 robot plugin against franky-sim on loopback (no robot).

1. control-loop timing at 10, 20 and 30 Hz: latency of one tick (send_action then get_observation),
   next to the bare franky calls it wraps (JointMotion preempt + state read + gripper width) in the same run
   (on a franky connection of their own),
   and how well the loop keeps its rate (median |period error|);
2. joint tracking while replaying a dataset recorded in the simulated world (moved to its first state
   first), at the dataset's fps: the measured joints and the commanded ones (libfranka's q_d) against the
   target sent one tick earlier, the overshoot past the last target, where disconnect leaves the arm, the
   ticks clamped, for the previous default (dynamics factor 0.5), today's (1.0) and the velocity
   feed-forward side by side, paced on the wall clock (as lerobot-replay) and on the arm's clock (franky-sim's
   runs slower than the wall clock here). ``--relative_dynamics_factor`` sets the loop timing's only;
3. runaways: replays started away from the episode's start on a busy machine (``runaway``);
4. the end of a fast stream (``stop``): 1 rad/s on joints 1 and 4 for 0.5 s, then the last target held,
   read between ticks as LeRobot's loops do (the FR3 test of that name), repeated: how far the measured and
   the commanded joints pass the last target, for the plugin that sends an unchanged target once (today)
   and one that re-plans it every tick (before 2026-12-21), interleaved run by run;
5. a policy in closed loop at the dataset's rate (``rollout``, ``--rollout_policy=<pretrained_model>``): the
   same two plugins interleaved, the tracking and end-of-stream measures of 2. A camera plays the training
   dataset's first episode in place of a real one, so the policy sees demonstration frames, not this arm;
6. the caller's thread after connect (``caller``, root only): a 20 Hz sine streamed as LeRobot's loops do
   (observation, ``--caller_work_ms`` of computing standing for a policy's inference and a camera's decode,
   action, LeRobot's ``precise_sleep``, which spins the last 10 ms of each tick) beside one CPU-bound
   process per core, with the caller's thread left on libfranka's SCHED_FIFO 99 (the plugin
   before 2026-12-25) and given back its own (today), interleaved: the work the other processes got done
   against the same processes alone, the loop's period error, the commanded joints' tracking and the arm
   clock's rate.

  MUJOCO_GL=egl python benchmarks/bench_fr3.py --output benchmarks/results_fr3.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from bench_scheduling import start_other_work, turns_per_s

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.fileio import set_thread_scheduling, write_file
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config, FrankaFR3Error
from lerobot_ag2manip.robots.franka_fr3.sim_server import FrankySimServer
from lerobot_ag2manip.sim.env import ACTION_NAMES


def _arm(values: dict) -> np.ndarray:
    """The 7 arm joints of an observation or of the action ``send_action`` returns."""
    return np.array([values[n] for n in ACTION_NAMES[:7]])


def _percentile(values, q):
    return float(np.percentile(values, q))


def _sine(start_q: np.ndarray, k: int, ticks: int) -> np.ndarray:
    return start_q + 0.05 * np.sin(2 * np.pi * k / ticks)


def _plugin_ticks(config: FrankaFR3Config, hz: float, ticks: int) -> tuple[list, list]:
    """Tick latencies (send_action then get_observation) and loop periods of the plugin."""
    robot = FrankaFR3(config)
    robot.connect()
    try:
        obs = robot.get_observation()
        start_q = _arm(obs)
        latencies, periods = [], []
        last = time.perf_counter()
        for k in range(ticks):
            tick_start = time.perf_counter()
            action = dict(zip(ACTION_NAMES[:7], _sine(start_q, k, ticks), strict=True))
            action[ACTION_NAMES[7]] = 0.08
            robot.send_action(action)
            robot.get_observation()
            latencies.append(time.perf_counter() - tick_start)
            time.sleep(max(0.0, 1.0 / hz - (time.perf_counter() - tick_start)))
            now = time.perf_counter()
            periods.append(now - last)
            last = now
        robot.move_to(start_q)
    finally:
        robot.disconnect()
    return latencies, periods


def _bare_ticks(ip: str, factor: float, hz: float, ticks: int) -> list:
    """The same tick with the bare franky calls the plugin wraps (JointMotion preempt + state read +
    gripper width), on a connection of its own."""
    import franky

    robot = franky.Robot(ip, realtime_config=franky.RealtimeConfig.Ignore)
    gripper = franky.Gripper(ip)
    robot.relative_dynamics_factor = factor
    start_q = np.asarray(robot.state.q)
    latencies = []
    for k in range(ticks):
        tick_start = time.perf_counter()
        robot.move(franky.JointMotion(_sine(start_q, k, ticks).tolist()), asynchronous=True)
        _ = robot.state.q, gripper.width
        latencies.append(time.perf_counter() - tick_start)
        time.sleep(max(0.0, 1.0 / hz - (time.perf_counter() - tick_start)))
    robot.move(franky.JointMotion(start_q.tolist()))
    return latencies


def bench_loop(ip: str, args, hz: float) -> dict:
    latencies, periods = _plugin_ticks(_config(ip, args), hz, args.ticks)
    bare = _bare_ticks(ip, args.relative_dynamics_factor, hz, args.ticks)
    return {
        "hz": hz,
        "ticks": args.ticks,
        "tick_ms_median": 1e3 * statistics.median(latencies),
        "tick_ms_p95": 1e3 * _percentile(latencies, 95),
        "bare_franky_ms_median": 1e3 * statistics.median(bare),
        "ratio_tick_vs_bare": statistics.median(latencies) / statistics.median(bare),
        "period_error_ms_median": 1e3 * statistics.median(abs(p - 1.0 / hz) for p in periods[1:]),
        "period_error_ms_p95": 1e3 * _percentile([abs(p - 1.0 / hz) for p in periods[1:]], 95),
    }


def _replay_episode(robot: FrankaFR3, actions: np.ndarray, fps: float, arm_clock: bool) -> dict:
    """One episode streamed as ``lerobot-replay`` does (observation, then action, each tick), paced on the
    wall clock or on the arm's; then the end of the stream: overshoot past the last target while it
    settles, and where ``disconnect`` leaves the arm."""
    measured_errors, commanded_errors, speeds = [], [], []
    previous_sent = previous_measured = None
    wall_start, arm_start = time.perf_counter(), robot.controller_time_s
    for k, action in enumerate(actions):
        obs = robot.get_observation()
        measured = _arm(obs)
        if previous_sent is not None:  # against the target sent one tick earlier
            measured_errors.append(np.abs(measured - previous_sent).max())
            commanded_errors.append(np.abs(robot.commanded_joint_positions() - previous_sent).max())
        sent = robot.send_action(dict(zip(ACTION_NAMES, action.tolist(), strict=True)))
        previous_sent = _arm(sent)
        if previous_measured is not None:  # the arm's fastest joint between ticks
            speeds.append(np.abs(measured - previous_measured).max() * fps)
        previous_measured = measured
        if arm_clock:
            while robot.controller_time_s < arm_start + (k + 1) / fps:
                time.sleep(0.0005)
        else:
            time.sleep(max(0.0, wall_start + (k + 1) / fps - time.perf_counter()))
    rate = (robot.controller_time_s - arm_start) / (time.perf_counter() - wall_start)
    over_measured, over_commanded = _overshoot(robot, actions[-1, :7], 1.5, actions[-1, :7] - actions[-2, :7])
    return {
        "measured": measured_errors,
        "commanded": commanded_errors,
        "mid_stream_speed": speeds[5:-5],  # away from the episode's start and end, where it may rest
        "overshoot_measured": over_measured,
        "overshoot_commanded": over_commanded,
        "arm_clock_rate": rate,
    }


# (name, relative_dynamics_factor, velocity_feedforward): the plugin's settings side by side
REPLAY_VARIANTS = (
    ("default before 2026-12-21", 0.5, False),
    ("default", FrankaFR3Config.relative_dynamics_factor, False),
    ("velocity feed-forward", FrankaFR3Config.relative_dynamics_factor, True),
)


def _overshoot(
    robot: FrankaFR3, last: np.ndarray, seconds: float, toward: np.ndarray | None = None
) -> tuple[float, float]:
    """How far the measured and the commanded joints pass the stream's last target ``last`` while the arm
    settles for ``seconds``, along ``toward`` (per joint: the way it moves to it; 0 for a joint at rest).
    Without ``toward`` each is judged from its own side: from where it is when the stream ends."""
    if toward is None:
        measured_toward, commanded_toward = (
            last - _arm(robot.get_observation()),
            last - robot.commanded_joint_positions(),
        )
    else:
        measured_toward = commanded_toward = toward

    def past_last(q: np.ndarray, way: np.ndarray) -> float:
        ahead = np.sign(way) * (np.abs(way) > 1e-4)
        return float(np.max(ahead * (q - last), initial=0.0))

    over_measured = over_commanded = 0.0
    settle_until = time.perf_counter() + seconds
    while time.perf_counter() < settle_until:
        over_measured = max(over_measured, past_last(_arm(robot.get_observation()), measured_toward))
        over_commanded = max(over_commanded, past_last(robot.commanded_joint_positions(), commanded_toward))
        time.sleep(0.002)
    return over_measured, over_commanded


def _recorded_episodes(root: Path, episodes: int) -> dict:
    """PushDrawer expert episodes recorded in the simulated world: actions and states per episode."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    record("PushDrawer", episodes, root, cameras="front", image_height=48, image_width=48, progress=False)
    dataset = LeRobotDataset("local/ag2manip_PushDrawer", root=root)
    frames = [dataset[i] for i in range(dataset.num_frames)]
    index = np.array([int(f["episode_index"]) for f in frames])
    actions = np.stack([f["action"].numpy() for f in frames]).astype(float)
    states = np.stack([f["observation.state"].numpy() for f in frames]).astype(float)
    return {
        "fps": dataset.fps,
        "frames": int(dataset.num_frames),
        "actions": [actions[index == ep] for ep in range(episodes)],
        "starts": [states[index == ep][0, :7] for ep in range(episodes)],
    }


def _final_error(config: FrankaFR3Config, last: np.ndarray) -> float:
    """Where the arm is at rest after the stream, read by a fresh client, against the last action."""
    reader = FrankaFR3(config)
    reader.connect()
    obs = reader.get_observation()
    reader.disconnect()
    return float(np.abs(_arm(obs) - last[:7]).max())


def bench_replay(ip: str, args, data: dict) -> list[dict]:
    """Each of ``REPLAY_VARIANTS`` (every target planned to rest, or passed at the stream's velocity),
    paced on the wall clock (as ``lerobot-replay``) and on the arm's clock (franky-sim's runs slow: see
    arm_clock_rate)."""
    rows = []
    for variant, factor, feedforward in REPLAY_VARIANTS:
        for arm_clock in (False, True):
            config = _config(ip, args, relative_dynamics_factor=factor, velocity_feedforward=feedforward)
            episodes_out, finals, clamps = [], [], 0
            for actions, start in zip(data["actions"], data["starts"], strict=True):
                robot = FrankaFR3(config)
                robot.connect()
                try:
                    robot.move_to(start)
                    episodes_out.append(_replay_episode(robot, actions, data["fps"], arm_clock))
                    clamps += robot.clamp_count
                finally:
                    robot.disconnect()  # finishes the stream at the last target, then joins
                finals.append(_final_error(config, actions[-1]))
            measured = np.concatenate([e["measured"] for e in episodes_out])
            commanded = np.concatenate([e["commanded"] for e in episodes_out])
            speeds = np.concatenate([e["mid_stream_speed"] for e in episodes_out])
            rows.append(
                {
                    "variant": variant,
                    "relative_dynamics_factor": factor,
                    "velocity_feedforward": feedforward,
                    "paced_on": "arm clock" if arm_clock else "wall clock",
                    "episodes": len(data["actions"]),
                    "frames": data["frames"],
                    "fps": data["fps"],
                    "measured_error_rad": _stats(measured),
                    "commanded_error_rad": _stats(commanded),
                    "overshoot_measured_rad_max": max(e["overshoot_measured"] for e in episodes_out),
                    "overshoot_commanded_rad_max": max(e["overshoot_commanded"] for e in episodes_out),
                    "final_error_rad_max": max(finals),
                    "mid_stream_ticks_at_rest": int(np.sum(speeds < 1e-3)),
                    "ticks_clamped": int(clamps),
                    "arm_clock_rate_median": statistics.median(e["arm_clock_rate"] for e in episodes_out),
                }
            )
            print("replay", rows[-1], flush=True)
    return rows


def bench_runaway(ip: str, args, data: dict) -> list[dict]:
    """Replays started away from the episode's first state (0.2-0.4 rad on joints 1, 2 and 4, the gap that
    ``lerobot-replay`` leaves: it does not move to the start), streamed as ``lerobot-replay`` does, then
    disconnected: per variant, how many ran away (stopped by the plugin's ``max_command_deviation`` guard,
    mid-stream or while ``disconnect`` finishes the stream) and where the arm ends. The runaway needs a busy
    machine (franky-sim's loop starved): run it beside other work."""
    rng = np.random.default_rng(args.seed)
    offsets = [rng.uniform(0.2, 0.4, 3) * rng.choice([-1.0, 1.0], 3) for _ in range(args.runaway_replays)]
    rows = []
    for variant, factor, feedforward in REPLAY_VARIANTS:
        config = _config(ip, args, relative_dynamics_factor=factor, velocity_feedforward=feedforward)
        mid_stream, finals = 0, []
        for r, offset in enumerate(offsets):
            episode = r % len(data["actions"])
            actions, start = data["actions"][episode], data["starts"][episode]
            robot = FrankaFR3(config)
            robot.connect()
            try:
                robot.move_to(start + np.r_[offset[0], offset[1], 0, offset[2], 0, 0, 0])  # clipped to limits
                try:
                    _replay_episode(robot, actions, data["fps"], arm_clock=False)
                except FrankaFR3Error as err:
                    if "ran away" not in str(err):
                        raise
                    mid_stream += 1
            finally:
                robot.disconnect()  # a runaway while it finishes the stream is stopped and logged
            finals.append(_final_error(config, actions[-1]))
            with_reset = FrankaFR3(config)
            with_reset.connect()
            with_reset.move_to(start)
            with_reset.disconnect()
        rows.append(
            {
                "variant": variant,
                "relative_dynamics_factor": factor,
                "velocity_feedforward": feedforward,
                "replays": len(offsets),
                "stopped_mid_stream": mid_stream,
                "ended_more_than_0.01_rad_off": int(np.sum(np.array(finals) > 0.01)),
                "final_error_rad": finals,
                "final_error_rad_median": float(np.median(finals)),
            }
        )
        print("runaway", rows[-1], flush=True)
    return rows


class _ReplanningFR3(FrankaFR3):
    """The plugin before 2026-12-21: every tick sends a new motion, also to the target already running."""

    @staticmethod
    def _running_motion_ends_at(sent: np.ndarray, previous: np.ndarray) -> bool:
        return False


# (name, plugin class, velocity_feedforward)
STOP_VARIANTS = (
    ("re-planned every tick (before 2026-12-21)", _ReplanningFR3, False),
    ("default", FrankaFR3, False),
    ("velocity feed-forward, re-planned every tick", _ReplanningFR3, True),
    ("velocity feed-forward", FrankaFR3, True),
)


def _fast_stream(robot: FrankaFR3) -> dict:
    """1 rad/s on joints 1 and 4 for 10 ticks at 20 Hz, then the last target for 20 more, wall-paced, an
    observation read before each action; the joints sampled every 4 ms in between, then for 1 s more."""
    obs = robot.get_observation()
    start, step = _arm(obs), np.r_[0.05, 0, 0, -0.05, 0, 0, 0]
    goal, moving = start + 10 * step, step != 0
    beyond_measured = beyond_commanded = 0.0
    wall_start, arm_start = time.perf_counter(), robot.controller_time_s

    def sample() -> None:
        nonlocal beyond_measured, beyond_commanded
        measured, commanded = _arm(robot.get_observation()), robot.commanded_joint_positions()
        beyond_measured = max(beyond_measured, float(np.max(((measured - goal) * np.sign(step))[moving])))
        beyond_commanded = max(beyond_commanded, float(np.max(((commanded - goal) * np.sign(step))[moving])))

    for k in range(30):
        tick_start = time.perf_counter()
        target = start + min(k, 10) * step
        action = {n: obs[n] for n in ACTION_NAMES} | dict(zip(ACTION_NAMES[:7], target, strict=True))
        robot.send_action(action)
        while time.perf_counter() < tick_start + 0.05:
            sample()
            time.sleep(0.004)
        obs = robot.get_observation()
    rate = (robot.controller_time_s - arm_start) / (time.perf_counter() - wall_start)
    settle_until = time.perf_counter() + 1.0
    while time.perf_counter() < settle_until:
        sample()
        time.sleep(0.004)
    return {
        "beyond_measured_rad": max(beyond_measured, 0.0),
        "beyond_commanded_rad": max(beyond_commanded, 0.0),
        "final_error_rad": float(np.abs(_arm(robot.get_observation()) - goal).max()),
        "arm_clock_rate": rate,
    }


def bench_stop(ip: str, args) -> list[dict]:
    """``STOP_VARIANTS`` interleaved, ``args.stop_runs`` fast streams each, every one from the same start."""
    runs = {name: [] for name, _, _ in STOP_VARIANTS}
    aborted = {name: [] for name, _, _ in STOP_VARIANTS}
    home = None
    for _ in range(args.stop_runs):
        for name, plugin, feedforward in STOP_VARIANTS:
            robot = plugin(_config(ip, args, velocity_feedforward=feedforward))
            robot.connect()
            try:
                home = _arm(robot.get_observation()) if home is None else home
                robot.move_to(home)
                runs[name].append(_fast_stream(robot))
                robot.move_to(home)
            except FrankaFR3Error as err:  # a motion libfranka aborted: counted, and the next run goes on
                aborted[name].append(str(err))
            finally:
                robot.disconnect()
    rows = []
    for name, plugin, feedforward in STOP_VARIANTS:
        mine = runs[name]
        rows.append(
            {
                "variant": name,
                "sends_unchanged_target_again": plugin is _ReplanningFR3,
                "velocity_feedforward": feedforward,
                "runs": len(mine),
                "aborted": aborted[name],
                **{
                    f"{key}_{stat}": fn([r[key] for r in mine])
                    for key in ("beyond_measured_rad", "beyond_commanded_rad", "final_error_rad")
                    for stat, fn in (("median", statistics.median), ("max", max))
                },
                "arm_clock_rate_median": statistics.median(r["arm_clock_rate"] for r in mine),
            }
        )
        print("stop", rows[-1], flush=True)
    return rows


def _policy(path: Path):
    """A checkpoint as lerobot-train writes it: the policy and its processors, loaded as lerobot-rollout
    does."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    config = PreTrainedConfig.from_pretrained(path)
    policy = get_policy_class(config.type).from_pretrained(path).eval()
    pre, post = make_pre_post_processors(config, pretrained_path=str(path))
    return policy, pre, post


def _rollout(robot: FrankaFR3, policy, pre, post, features: dict, task: str, ticks: int, hz: float) -> dict:
    """A policy in closed loop on the arm, wall-paced at ``hz`` as lerobot-rollout runs it (observation,
    inference, action, each tick); then the last target held for 1 s."""
    import torch
    from lerobot.common.control_utils import predict_action
    from lerobot.utils.feature_utils import build_dataset_frame

    policy.reset()
    measured_errors, commanded_errors, speeds, inference_s, ask_lead = [], [], [], [], []
    previous_sent = previous_measured = None
    over_step = over_lead = 0  # ticks whose ask is beyond the step clamp / the lead clamp (either may bind)
    step, lead = robot.config.max_joint_step, robot.config.max_lead
    wall_start, arm_start = time.perf_counter(), robot.controller_time_s
    for k in range(ticks):
        obs = robot.get_observation()
        measured = _arm(obs)
        if previous_sent is not None:
            measured_errors.append(np.abs(measured - previous_sent).max())
            commanded_errors.append(np.abs(robot.commanded_joint_positions() - previous_sent).max())
            speeds.append(np.abs(measured - previous_measured).max() * hz)
        previous_measured = measured
        start = time.perf_counter()
        frame = build_dataset_frame(features, obs, prefix="observation")
        action = predict_action(frame, policy, torch.device("cpu"), pre, post, False, task, "franka_fr3")
        inference_s.append(time.perf_counter() - start)
        asked = action.squeeze(0).numpy().astype(float)
        reference = measured if previous_sent is None else previous_sent
        over_step += int(np.abs(asked[:7] - reference).max() > step + 1e-9)
        over_lead += int(np.abs(asked[:7] - measured).max() > lead + 1e-9)
        ask_lead.append(np.abs(asked[:7] - measured).max())
        sent = robot.send_action(dict(zip(ACTION_NAMES, asked.tolist(), strict=True)))
        previous_sent = _arm(sent)
        time.sleep(max(0.0, wall_start + (k + 1) / hz - time.perf_counter()))
    rate = (robot.controller_time_s - arm_start) / (time.perf_counter() - wall_start)
    # A policy's stream ends wherever its last chunk was, and may have turned: the measured joints, far
    # behind the command, can still be on the other side of the last target; each is judged from its side.
    over_measured, over_commanded = _overshoot(robot, previous_sent, 1.5)
    return {
        "measured": measured_errors,
        "commanded": commanded_errors,
        "mid_stream_speed": speeds[5:-5],
        "overshoot_measured": over_measured,
        "overshoot_commanded": over_commanded,
        "ticks_asking_past_step_clamp": over_step,
        "ticks_asking_past_lead_clamp": over_lead,
        "ask_ahead_of_measured_rad": ask_lead,
        "inference_ms_median": 1e3 * statistics.median(inference_s),
        "arm_clock_rate": rate,
    }


def bench_rollout(ip: str, args, work: Path) -> list[dict]:
    """The plugin with and without re-planning an unchanged target, interleaved: ``args.rollouts``
    closed-loop rollouts each of ``args.rollout_policy``, from the first state of the dataset it was trained
    on (train_config.json), a camera playing that dataset's video in place of a real one."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ag2manip.cameras.video_file import VideoFileCameraConfig

    trained_on = json.loads((args.rollout_policy / "train_config.json").read_text())["dataset"]
    root = Path(trained_on["root"])
    dataset = LeRobotDataset(trained_on["repo_id"], root=root)
    policy, pre, post = _policy(args.rollout_policy)
    first = range(int(dataset.meta.episodes["length"][0]))
    cameras = {}
    for key in policy.config.image_features:  # re-encoded: the dataset's AV1 is not one OpenCV reads
        _, height, width = policy.config.image_features[key].shape
        video = work / f"{key}.mp4"
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), dataset.fps, (width, height))
        for i in first:
            image = (255 * dataset[i][key].permute(1, 2, 0).numpy()).astype(np.uint8)
            writer.write(cv2.cvtColor(cv2.resize(image, (width, height)), cv2.COLOR_RGB2BGR))
        writer.release()
        cameras[key.removeprefix("observation.images.")] = VideoFileCameraConfig(
            path=video, fps=int(dataset.fps), width=width, height=height
        )
    features = {k: v for k, v in dataset.features.items() if k in policy.config.input_features}
    recorded = dataset.hf_dataset.with_format("numpy")
    # How far the training data's actions run ahead of its states: the simulated arm's own lag.
    data_ahead = np.abs(np.stack(recorded["action"])[:, :7] - np.stack(recorded["observation.state"])[:, :7])
    start = dataset[0]["observation.state"].numpy()[:7].astype(float)
    task = dataset.meta.tasks.index[0]
    ticks = round(args.rollout_seconds * dataset.fps)
    variants = [(name, plugin) for name, plugin, feedforward in STOP_VARIANTS if not feedforward]
    runs = {name: [] for name, _ in variants}
    clamps = dict.fromkeys(runs, 0)
    for _ in range(args.rollouts):
        for name, plugin in variants:
            robot = plugin(_config(ip, args, cameras=cameras))
            robot.connect()
            try:
                robot.move_to(start)
                runs[name].append(
                    _rollout(robot, policy, pre, post, features, task, ticks, float(dataset.fps))
                )
                clamps[name] += robot.clamp_count
                robot.move_to(start)
            finally:
                robot.disconnect()
    rows = []
    for name, mine in runs.items():
        rows.append(
            {
                "variant": name,
                "policy": str(args.rollout_policy),
                "training_data_action_ahead_of_state_rad": _stats(data_ahead.max(axis=1)),
                "rollouts": len(mine),
                "ticks_per_rollout": ticks,
                "measured_error_rad": _stats(np.concatenate([r["measured"] for r in mine])),
                "commanded_error_rad": _stats(np.concatenate([r["commanded"] for r in mine])),
                "mid_stream_ticks_at_rest": int(
                    sum(np.sum(np.array(r["mid_stream_speed"]) < 1e-3) for r in mine)
                ),
                "overshoot_measured_rad_max": max(r["overshoot_measured"] for r in mine),
                "overshoot_commanded_rad_max": max(r["overshoot_commanded"] for r in mine),
                "ticks_clamped": clamps[name],
                "ticks_asking_past_step_clamp": sum(r["ticks_asking_past_step_clamp"] for r in mine),
                "ticks_asking_past_lead_clamp": sum(r["ticks_asking_past_lead_clamp"] for r in mine),
                "ask_ahead_of_measured_rad": _stats(
                    np.concatenate([r["ask_ahead_of_measured_rad"] for r in mine])
                ),
                "inference_ms_median": statistics.median(r["inference_ms_median"] for r in mine),
                "arm_clock_rate_median": statistics.median(r["arm_clock_rate"] for r in mine),
            }
        )
        print("rollout", rows[-1], flush=True)
    return rows


def _lerobot_loop(robot: FrankaFR3, hz: float, seconds: float, work_s: float) -> dict:
    """A sine on joints 1 and 4 streamed as LeRobot's record / replay / rollout loops do, computing for
    ``work_s`` each tick (a policy's inference)."""
    from lerobot.utils.robot_utils import precise_sleep

    start_q = _arm(robot.get_observation())
    direction = np.r_[1.0, 0, 0, -1.0, 0, 0, 0]
    ticks = int(seconds * hz)
    periods, commanded, overruns = [], [], 0
    previous_sent, last = None, time.perf_counter()
    wall_start, arm_start = last, robot.controller_time_s
    for k in range(ticks):
        tick_start = time.perf_counter()
        obs = robot.get_observation()
        if previous_sent is not None:
            commanded.append(np.abs(robot.commanded_joint_positions() - previous_sent).max())
        busy_until = time.perf_counter() + work_s
        while time.perf_counter() < busy_until:
            pass
        target = start_q + direction * 0.1 * np.sin(2 * np.pi * k / (2 * hz))  # 0.31 rad/s at most
        action = dict(zip(ACTION_NAMES[:7], target.tolist(), strict=True)) | {
            ACTION_NAMES[7]: obs[ACTION_NAMES[7]]
        }
        previous_sent = _arm(robot.send_action(action))
        left = 1.0 / hz - (time.perf_counter() - tick_start)
        overruns += left < 0
        precise_sleep(max(left, 0.0))
        now = time.perf_counter()
        periods.append(abs(now - last - 1.0 / hz))
        last = now
    arm_rate = (robot.controller_time_s - arm_start) / (time.perf_counter() - wall_start)
    robot.move_to(start_q)
    return {
        "period_error_ms": {k: 1e3 * v for k, v in _stats(np.array(periods[1:])).items()},
        "commanded_error_rad": _stats(np.array(commanded)),
        "arm_clock_rate": arm_rate,
        "ticks_overrun": int(overruns),
        "ticks": ticks,
    }


def bench_caller(ip: str, args) -> dict:
    """The caller's thread on libfranka's SCHED_FIFO 99 after connect (before) or on its own (now)."""
    if os.geteuid() != 0:
        return {"skipped": "needs root (libfranka raises a thread's priority only where the user may)"}
    rows, alone = [], []
    seconds = args.caller_seconds
    for repeat in range(args.caller_repeats):
        alone.append(turns_per_s(start_other_work(seconds), seconds))
        for variant in ("caller on SCHED_FIFO 99 (before)", "caller on its own scheduler (now)"):
            robot = FrankaFR3(_config(ip, args))
            robot.connect()
            own = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
            try:
                if "before" in variant:
                    set_thread_scheduling((os.SCHED_FIFO, 99))  # where libfranka's connect had left it
                others = start_other_work(seconds)
                row = _lerobot_loop(robot, 20.0, seconds, args.caller_work_ms / 1e3)
                row["other_work_turns_per_s"] = turns_per_s(others, seconds)
            finally:
                set_thread_scheduling(own)
                robot.disconnect()
            rows.append({"variant": variant, "repeat": repeat, **row})
            print("caller", variant, {k: v for k, v in row.items() if k != "period_error_ms"}, flush=True)
    base = statistics.median(alone)
    summary = {}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        summary[variant] = {
            "other_work_share_of_alone": statistics.median(r["other_work_turns_per_s"] for r in mine) / base,
            "period_error_ms_median": statistics.median(r["period_error_ms"]["median"] for r in mine),
            "period_error_ms_p95": statistics.median(r["period_error_ms"]["p95"] for r in mine),
            "commanded_error_rad_median": statistics.median(r["commanded_error_rad"]["median"] for r in mine),
            "commanded_error_rad_p95": statistics.median(r["commanded_error_rad"]["p95"] for r in mine),
            "arm_clock_rate": statistics.median(r["arm_clock_rate"] for r in mine),
            "ticks_overrun_share": statistics.median(r["ticks_overrun"] / r["ticks"] for r in mine),
        }
    return {
        "seconds": seconds,
        "work_ms": args.caller_work_ms,
        "repeats": args.caller_repeats,
        "other_work_alone_turns_per_s": base,
        "rows": rows,
        "summary": summary,
    }


def _stats(values: np.ndarray) -> dict:
    return {
        "median": float(np.median(values)),
        "p95": _percentile(values, 95),
        "max": float(np.max(values)),
    }


def _config(ip: str, args, **changes) -> FrankaFR3Config:
    settings = {"relative_dynamics_factor": args.relative_dynamics_factor, **changes}
    return FrankaFR3Config(ip=ip, max_joint_speed=args.max_joint_speed, **settings)


SECTIONS = ("loop", "replay", "runaway", "stop", "rollout", "caller")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sections", default="loop,replay", help=f"comma-separated, of {SECTIONS}")
    parser.add_argument("--ticks", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--runaway_replays", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="the runaway section's start offsets")
    parser.add_argument("--stop_runs", type=int, default=10, help="fast streams per variant (stop)")
    parser.add_argument("--rollout_policy", type=Path, help="a pretrained_model folder (rollout)")
    parser.add_argument("--rollouts", type=int, default=3, help="rollouts per variant (rollout)")
    parser.add_argument("--rollout_seconds", type=float, default=6.0)
    parser.add_argument("--caller_seconds", type=float, default=8.0, help="each stream (caller)")
    parser.add_argument("--caller_work_ms", type=float, default=35.0, help="computing per tick (caller)")
    parser.add_argument("--caller_repeats", type=int, default=3, help="interleaved repeats (caller)")
    parser.add_argument("--ip", default="127.0.0.3")
    parser.add_argument(
        "--relative_dynamics_factor", type=float, default=FrankaFR3Config.relative_dynamics_factor
    )
    parser.add_argument("--max_joint_speed", type=float, default=FrankaFR3Config.max_joint_speed)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_fr3.json"))
    args = parser.parse_args()
    logging.getLogger("lerobot_ag2manip.robots.franka_fr3").setLevel(logging.ERROR)  # clamps are counted
    sections = args.sections.split(",")
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise SystemExit(f"--sections: unknown {unknown}: expected some of {list(SECTIONS)}")
    # The sections run write their keys; the others' results in --output are kept.
    results = json.loads(args.output.read_text()) if args.output.is_file() else {}
    work = Path(tempfile.mkdtemp())
    try:
        needs_data = {"replay", "runaway"} & set(sections)
        data = _recorded_episodes(work / "rec", args.episodes) if needs_data else None
        with FrankySimServer(args.ip) as ip:
            if "loop" in sections:
                results["loop"] = [bench_loop(ip, args, hz) for hz in (10.0, 20.0, 30.0)]
                results["config"] = {
                    "relative_dynamics_factor": args.relative_dynamics_factor,
                    "max_joint_speed": args.max_joint_speed,
                }
            if "replay" in sections:
                results["replay"] = bench_replay(ip, args, data)
            if "runaway" in sections:
                results["runaway"] = {"seed": args.seed, "rows": bench_runaway(ip, args, data)}
            if "stop" in sections:
                results["stop"] = bench_stop(ip, args)
            if "rollout" in sections:
                results["rollout"] = bench_rollout(ip, args, work)
            if "caller" in sections:
                results["caller"] = bench_caller(ip, args)
    finally:
        shutil.rmtree(work)
    write_file(args.output, lambda tmp: tmp.write_text(json.dumps(results, indent=2)))
    for row in results.get("loop", []):
        print("loop", {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})


if __name__ == "__main__":
    main()
