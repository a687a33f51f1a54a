"""Benchmark of retargeting (issue: retargeting the proxy's skill to the FR3 with mink).

Measures, in one run on this machine:
  1. IK solves/s: ``ArmIK.step`` (the retargeter's control step: TCP frame + posture tasks under joint,
     speed and collision limits in the task's scene, non-arm joints frozen), next to bare ``mink.solve_ik`` +
     ``integrate_inplace`` on the same configuration, tasks and limits, and next to bare ``mink.solve_ik`` on
     the FR3 alone without collision limits (what the scripted expert solves); a target moving on a circle;
  2. the privileged reference: the scripted (state-based) proxy's trajectory of ``--scripted_seeds`` seeds
     per task, planned and checked in the FR3 env (no recording): success, failure reasons, plan seconds;
  3. timing within an acceleration limit: the same scripted trajectories planned as the IK ticks them and
     timed within ``--accelerations`` (``RetargetSettings.max_joint_acceleration``): FR3 success, what the
     plan asks of the arm (its fastest joint's acceleration per tick, p95 and max, from rest to rest), plan
     ticks and the steps to success;
  4. a trained proxy to a dataset: PPO on each task with the oracle (state) reward, trained here when
     ``--work_dir`` has none yet, then ``ag2manip-retarget --episodes=N`` (3 cameras at 128 px, masks, video):
     seconds per stage, proxy success, FR3 success and the loss in points on the same rollouts.
Rates are medians of ``--repeats`` runs (these machines are noisy).

    MUJOCO_GL=egl python benchmarks/bench_retarget.py --work_dir=outputs/bench_retarget \
      --output=benchmarks/results_retarget.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections import Counter
from pathlib import Path

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL=egl before anything imports mujoco

# isort: split
import mink
import numpy as np

from lerobot_ag2manip.geometry import Pose
from lerobot_ag2manip.proxy.config import TrainProxyConfig
from lerobot_ag2manip.proxy.env import ProxyEnv
from lerobot_ag2manip.proxy.scripted import scripted_trajectory
from lerobot_ag2manip.proxy.train import train_proxy
from lerobot_ag2manip.retarget.pipeline import RetargetConfig, plan_for, retarget
from lerobot_ag2manip.retarget.planner import RetargetSettings
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.ik import IK_DAMPING, IK_SOLVER, ArmIK
from lerobot_ag2manip.sim.scene import ARM_JOINTS, TCP_SITE, fr3_model
from lerobot_ag2manip.sim.scripted.fr3 import MAX_JOINT_SPEED

TASKS = ("PushDrawer", "CloseCabinet", "PickBag", "MoveBasket")


def _circle(configuration: mink.Configuration, site: str, k: int) -> mink.SE3:
    pose = configuration.get_transform_frame_to_world(site, "site")
    angle = 2 * np.pi * k / 200
    offset = 0.1 * np.array([np.cos(angle) - 1.0, np.sin(angle), 0.0])
    return mink.SE3.from_rotation_and_translation(pose.rotation(), pose.translation() + 0.02 * offset)


def _rates(fns: list, n: int, repeats: int) -> list[float]:
    """Median calls/s of each ``fn(k)``; the repeats interleave the functions, so they share the noise."""
    rates = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, rates, strict=True):
            start = time.perf_counter()
            for k in range(n):
                fn(k)
            out.append(n / (time.perf_counter() - start))
    return [statistics.median(r) for r in rates]


def bench_ik(task: str, repeats: int) -> dict:
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    env.reset(seed=0)
    ik = ArmIK(env.model, env.embodiment.robot, MAX_JOINT_SPEED)
    dt = env.control_dt / ik.iterations

    def ours(k: int) -> None:
        if k == 0:
            ik.reset(env.data.qpos)
        target = _circle(ik.configuration, TCP_SITE, k)
        ik.step(Pose(target.translation(), target.rotation().as_matrix()), env.control_dt)

    def bare_same(k: int) -> None:
        if k == 0:
            ik.reset(env.data.qpos)
        ik.tcp_task.set_target(_circle(ik.configuration, TCP_SITE, k))
        for _ in range(ik.iterations):
            velocity = mink.solve_ik(
                ik.configuration,
                [ik.tcp_task, ik.posture_task],
                dt,
                IK_SOLVER,
                IK_DAMPING,
                limits=ik.limits,
                constraints=ik.freeze,
            )
            ik.configuration.integrate_inplace(velocity, dt)

    model = fr3_model()
    configuration = mink.Configuration(model)
    frame = mink.FrameTask(TCP_SITE, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1.0)
    posture = mink.PostureTask(model, cost=1e-2)
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, dict.fromkeys(ARM_JOINTS, MAX_JOINT_SPEED)),
    ]
    start = np.zeros(model.nq)
    start[:7] = env.agent_pos()[:7]

    def bare_fr3(k: int) -> None:
        if k == 0:
            configuration.update(start)
            posture.set_target(start)
        frame.set_target(_circle(configuration, TCP_SITE, k))
        for _ in range(ik.iterations):
            velocity = mink.solve_ik(
                configuration, [frame, posture], dt, IK_SOLVER, IK_DAMPING, limits=limits
            )
            configuration.integrate_inplace(velocity, dt)

    n, i = 200, ik.iterations  # each call: one target, ``iterations`` QP solves
    steps, same, alone = _rates([ours, bare_same, bare_fr3], n, repeats)
    same, alone = same * i, alone * i
    env.close()
    return {
        "task": task,
        "ours_control_steps_per_s": round(steps, 1),
        "ours_qp_solves_per_s": round(steps * i, 1),
        "bare_mink_same_configuration_solves_per_s": round(same, 1),
        "bare_mink_fr3_alone_no_collision_solves_per_s": round(alone, 1),
        "ratio_ours_to_bare_same": round(steps * i / same, 3),
        "ratio_ours_to_bare_fr3_alone": round(steps * i / alone, 3),
        "collision_geom_pairs": {
            "robot": len(ik.arm_geoms) + len(ik.hand_geoms),
            "static": len(ik.static_geoms),
        },
    }


def bench_scripted(task: str, seeds: int) -> dict:
    env = ProxyEnv(task, render_reward=False)
    results = []
    for seed in range(300, 300 + seeds):
        trajectory = scripted_trajectory(env, seed)
        if not trajectory.success:
            results.append({"seed": seed, "proxy_success": False})
            continue
        start = time.perf_counter()
        plan, report = plan_for(trajectory)
        results.append(
            {
                "seed": seed,
                "proxy_success": True,
                "success": report["success"],
                "reason": report["reason"],
                "plan_and_check_s": round(time.perf_counter() - start, 3),
                "mode": plan.mode,
                "grasp": plan.grasp,
                "max_slip_m": round(report["max_slip_m"], 4),
                "ik_position_error_median_m": plan.summary()["ik_position_error_median_m"],
            }
        )
    env.close()
    planned = [r for r in results if r["proxy_success"]]
    return {
        "task": task,
        "seeds": seeds,
        "proxy_successes": len(planned),
        "fr3_successes": sum(r["success"] for r in planned),
        "failure_reasons": dict(Counter(r["reason"] for r in planned if not r["success"])),
        "plan_and_check_s_median": statistics.median(r["plan_and_check_s"] for r in planned),
        "episodes": results,
    }


def _plan_acceleration(plan, start: np.ndarray, dt: float) -> np.ndarray:
    """(ticks + 1,) the fastest arm joint's acceleration at every tick of ``plan`` (rad/s^2), at rest before
    the start (``start``, the arm's joints) and after the end."""
    joints = np.vstack([start[None], plan.actions[:, :7]])
    rest = np.zeros((1, 7))
    velocity = np.vstack([rest, np.diff(joints, axis=0) / dt, rest])
    return np.abs(np.diff(velocity, axis=0)).max(axis=1) / dt


def bench_timing(task: str, seeds: int, accelerations: list[float | None]) -> dict:
    env = ProxyEnv(task, render_reward=False)
    trajectories = [scripted_trajectory(env, seed) for seed in range(300, 300 + seeds)]
    env.close()
    fr3 = Ag2ManipEnv(task, obs_type="agent_pos")  # where each seed's arm rests before its plan
    starts = {}
    for trajectory in trajectories:
        fr3.reset(seed=trajectory.seed)
        starts[trajectory.seed] = fr3.agent_pos()[:7].copy()
    dt = fr3.control_dt
    fr3.close()
    rows = []
    for limit in accelerations:
        settings = RetargetSettings(max_joint_acceleration=limit)
        acc, ticks, steps, successes, reasons = [], [], [], 0, Counter()
        for trajectory in (t for t in trajectories if t.success):
            plan, report = plan_for(trajectory, settings)
            acc.append(_plan_acceleration(plan, starts[trajectory.seed], dt))
            ticks.append(len(plan.actions))
            successes += report["success"]
            if report["success"]:
                steps.append(report["steps"])
            else:
                reasons[report["reason"]] += 1
        per_tick = np.concatenate(acc)
        rows.append(
            {
                "max_joint_acceleration": limit,
                "planned": len(ticks),
                "fr3_successes": successes,
                "failure_reasons": dict(reasons),
                "acceleration_p95": round(float(np.percentile(per_tick, 95)), 2),
                "acceleration_max": round(float(per_tick.max()), 2),
                "plan_ticks_median": statistics.median(ticks),
                "steps_to_success_median": statistics.median(steps) if steps else None,
            }
        )
    return {"task": task, "seeds": seeds, "rows": rows}


def bench_trained(task: str, work: Path, episodes: int, proxy_minutes: float) -> dict:
    run = work / "proxy" / task
    if not (run / "summary.json").is_file():
        train_proxy(
            TrainProxyConfig(
                task=task,
                reward="oracle",
                output_dir=run,
                max_minutes=proxy_minutes,
                eval_episodes=10,
                seed=0,
            )
        )
    proxy = json.loads((run / "summary.json").read_text())
    out = work / "retarget" / task
    proxy_row = {k: proxy[k] for k in ("reward", "eval_success_rate", "steps", "wall_s")}
    try:
        summary = retarget(RetargetConfig(input=run, output_dir=out, episodes=episodes, overwrite=True))
    except RuntimeError as err:  # the proxy never succeeded: nothing to retarget
        return {"task": task, "proxy": proxy_row, "error": str(err)}
    keys = (
        "attempts_total",
        "proxy_success_rate",
        "retargeted_success_rate",
        "retargeted_success_given_proxy",
        "loss_points",
        "failure_reasons",
        "episodes",
        "ik",
        "wall_s",
    )
    return {
        "task": task,
        "proxy": proxy_row,
        **{k: summary[k] for k in keys},
        "seconds_per_episode": round(summary["wall_s"]["total"] / max(summary["episodes"], 1), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/bench_retarget"))
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_retarget.json"))
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scripted_seeds", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--proxy_minutes", type=float, default=3.0)
    parser.add_argument("--sections", default="ik,scripted,timing,trained")
    parser.add_argument(
        "--accelerations", default="none,10,5", help="max_joint_acceleration values (rad/s^2) for timing"
    )
    args = parser.parse_args()
    sections = args.sections.split(",")
    tasks = args.tasks.split(",")
    accelerations = [None if a == "none" else float(a) for a in args.accelerations.split(",")]
    results = json.loads(args.output.read_text()) if args.output.is_file() else {}
    results["machine"] = {"cpus": os.cpu_count()}
    runs = {
        "ik": lambda task: bench_ik(task, args.repeats),
        "scripted": lambda task: bench_scripted(task, args.scripted_seeds),
        "timing": lambda task: bench_timing(task, args.scripted_seeds, accelerations),
        "trained": lambda task: bench_trained(task, args.work_dir, args.episodes, args.proxy_minutes),
    }
    for section in sections:
        # a rerun of some tasks replaces their rows and keeps the others'; written after every row
        rows = {row["task"]: row for row in results.get(section, [])}
        for task in tasks:
            rows[task] = runs[section](task)
            results[section] = [rows[t] for t in TASKS if t in rows]
            args.output.write_text(json.dumps(results, indent=1))
    for section in ("ik", "scripted", "timing", "trained"):
        for row in results.get(section, []):
            print(section, json.dumps({k: v for k, v in row.items() if k != "episodes"}))


if __name__ == "__main__":
    main()
