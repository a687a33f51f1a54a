"""Benchmark of the FR3 robot plugin against franky-sim on loopback (no robot).

1. control-loop timing at 10, 20 and 30 Hz: latency of one tick (send_action then get_observation),
   next to the bare franky calls it wraps (JointMotion preempt + state read + gripper width) in the same run,
   and how well the loop keeps its rate (median |period error|);
2. joint tracking error while replaying a dataset recorded in the simulated world (moved to its first
   state first), at the dataset's fps.

  MUJOCO_GL=egl python benchmarks/bench_fr3.py --output benchmarks/results_fr3.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.robots.franka_fr3.sim_server import FrankySimServer
from lerobot_ag2manip.sim.env import ACTION_NAMES


def _percentile(values, q):
    return float(np.percentile(values, q))


def bench_loop(robot: FrankaFR3, hz: float, ticks: int) -> dict:
    import franky

    obs = robot.get_observation()
    start_q = np.array([obs[n] for n in ACTION_NAMES[:7]])
    latencies, periods = [], []
    last = time.perf_counter()
    for k in range(ticks):
        tick_start = time.perf_counter()
        action = dict(zip(ACTION_NAMES[:7], start_q + 0.05 * np.sin(2 * np.pi * k / ticks), strict=True))
        action[ACTION_NAMES[7]] = 0.08
        robot.send_action(action)
        robot.get_observation()
        latencies.append(time.perf_counter() - tick_start)
        time.sleep(max(0.0, 1.0 / hz - (time.perf_counter() - tick_start)))
        now = time.perf_counter()
        periods.append(now - last)
        last = now
    # The same tick with bare franky calls on the same connection.
    bare = []
    raw, gripper = robot._robot, robot._gripper
    for k in range(ticks):
        tick_start = time.perf_counter()
        raw.move(
            franky.JointMotion((start_q + 0.05 * np.sin(2 * np.pi * k / ticks)).tolist()), asynchronous=True
        )
        _ = raw.state.q, gripper.width
        bare.append(time.perf_counter() - tick_start)
        time.sleep(max(0.0, 1.0 / hz - (time.perf_counter() - tick_start)))
    robot.move_to(start_q)
    return {
        "hz": hz,
        "ticks": ticks,
        "tick_ms_median": 1e3 * statistics.median(latencies),
        "tick_ms_p95": 1e3 * _percentile(latencies, 95),
        "bare_franky_ms_median": 1e3 * statistics.median(bare),
        "ratio_tick_vs_bare": statistics.median(latencies) / statistics.median(bare),
        "period_error_ms_median": 1e3 * statistics.median(abs(p - 1.0 / hz) for p in periods[1:]),
        "period_error_ms_p95": 1e3 * _percentile([abs(p - 1.0 / hz) for p in periods[1:]], 95),
    }


def bench_replay(robot: FrankaFR3, episodes: int) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    work = Path(tempfile.mkdtemp())
    try:
        root = work / "rec"
        record("PushDrawer", episodes, root, cameras="front", image_height=48, image_width=48, progress=False)
        dataset = LeRobotDataset("local/ag2manip_PushDrawer", root=root)
        actions = np.stack([dataset[i]["action"].numpy() for i in range(dataset.num_frames)])
        states = np.stack([dataset[i]["observation.state"].numpy() for i in range(dataset.num_frames)])
        episode_index = np.array([int(dataset[i]["episode_index"]) for i in range(dataset.num_frames)])
        errors, clamps = [], 0
        for ep in range(episodes):
            rows = np.flatnonzero(episode_index == ep)
            robot.move_to(states[rows[0], :7])
            before = robot.clamp_count
            commanded = None
            for row in rows:
                tick_start = time.perf_counter()
                obs = robot.get_observation()
                if commanded is not None:  # error w.r.t. the target sent one tick earlier
                    measured = np.array([obs[n] for n in ACTION_NAMES[:7]])
                    errors.append(np.abs(measured - commanded).max())
                sent = robot.send_action(dict(zip(ACTION_NAMES, actions[row].tolist(), strict=True)))
                commanded = np.array([sent[n] for n in ACTION_NAMES[:7]])
                time.sleep(max(0.0, 1.0 / dataset.fps - (time.perf_counter() - tick_start)))
            clamps += robot.clamp_count - before
        return {
            "episodes": episodes,
            "frames": int(dataset.num_frames),
            "fps": dataset.fps,
            "tracking_error_rad_median": float(np.median(errors)),
            "tracking_error_rad_p95": _percentile(errors, 95),
            "tracking_error_rad_max": float(np.max(errors)),
            "ticks_clamped": int(clamps),
        }
    finally:
        shutil.rmtree(work)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--ticks", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--ip", default="127.0.0.3")
    parser.add_argument(
        "--relative_dynamics_factor", type=float, default=FrankaFR3Config.relative_dynamics_factor
    )
    parser.add_argument("--max_joint_speed", type=float, default=FrankaFR3Config.max_joint_speed)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_fr3.json"))
    args = parser.parse_args()
    with FrankySimServer(args.ip) as ip:
        robot = FrankaFR3(
            FrankaFR3Config(
                ip=ip,
                relative_dynamics_factor=args.relative_dynamics_factor,
                max_joint_speed=args.max_joint_speed,
            )
        )
        robot.connect()
        try:
            results = {
                "loop": [bench_loop(robot, hz, args.ticks) for hz in (10.0, 20.0, 30.0)],
                "replay": bench_replay(robot, args.episodes),
                "config": {
                    "relative_dynamics_factor": robot.config.relative_dynamics_factor,
                    "max_joint_speed": robot.config.max_joint_speed,
                },
            }
        finally:
            robot.disconnect()
    args.output.write_text(json.dumps(results, indent=2))
    for row in results["loop"]:
        print("loop", {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})
    print("replay", results["replay"])


if __name__ == "__main__":
    main()
