"""Benchmark of the simulated world (issue: the simulated world).

Measures, in one run on this machine:
  1. env steps/s without rendering and with 1 and 3 cameras at 96, 128 and 224 px, next to bare `mj_step`
     (same model, same substeps) and bare `mujoco.Renderer` rates;
  2. scripted-agent success per task over N seeds, for the FR3 expert and the human hand (and, section
     `suboptimal`, over 10 seeds with every degradation on);
  3. wall time to record 20 episodes with `ag2manip-record` (3 cameras, 128 px, masks on), per embodiment;
  4. render rate at 128 px of the shipped settings against MuJoCo's defaults (full FR3 meshes, shadows, MSAA);
  5. reading a recording back through LeRobotDataset with each video decoder (torchcodec needs FFmpeg's
     libraries, which tools/setup.sh installs; PyAV is LeRobot's fallback).
Repeats each rate `--repeats` times and reports medians (these machines are noisy).

    MUJOCO_GL=egl python benchmarks/bench_sim.py --output benchmarks/results_sim.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL=egl before anything imports mujoco

# isort: split
import mujoco
import numpy as np

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.scripted import scripted_agent
from lerobot_ag2manip.sim.scripted.plan import run_expert_episode
from lerobot_ag2manip.sim.tasks import task_names


def _rate(fn, n: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def bench_steps(task: str, repeats: int) -> list[dict]:
    rows = []
    bare = Ag2ManipEnv(task, obs_type="agent_pos")
    bare.reset(seed=0)
    hold = bare.agent_pos()
    n_sub = bare.n_substeps
    bare_step = _rate(lambda: mujoco.mj_step(bare.model, bare.data, nstep=n_sub), 300, repeats)
    env_step = _rate(lambda: bare.step(hold), 300, repeats)
    rows.append(
        {
            "task": task,
            "cameras": 0,
            "px": 0,
            "env_steps_s": env_step,
            "bare_mj_step_s": bare_step,
            "ratio_env_vs_bare": env_step / bare_step,
        }
    )
    bare.close()
    for px in (96, 128, 224):
        for cams in ("front", "front,left,right"):
            env = Ag2ManipEnv(task, cameras=cams, image_height=px, image_width=px)
            env.reset(seed=0)
            n_cams = len(env.cameras)
            steps = _rate(lambda env=env: env.step(hold), 60, repeats)
            renderer = mujoco.Renderer(env.model, px, px)

            def bare_render(renderer=renderer, env=env):
                for cam in env.cameras:
                    renderer.update_scene(env.data, camera=cam)
                    renderer.render()

            env.model.vis.quality.offsamples = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            bare_rate = _rate(bare_render, 60, repeats)  # frames of all cameras per second
            renderer.close()
            bare_step_render = 1.0 / (1.0 / bare_step + 1.0 / bare_rate)
            rows.append(
                {
                    "task": task,
                    "cameras": n_cams,
                    "px": px,
                    "env_steps_s": steps,
                    "bare_renderer_sets_s": bare_rate,
                    "bare_step_plus_render_s": bare_step_render,
                    "ratio_env_vs_bare": steps / bare_step_render,
                }
            )
            env.close()
    return rows


def bench_render_settings(task: str, repeats: int) -> list[dict]:
    from lerobot_ag2manip.sim.scene import DEFAULT_MESH_DETAIL, HOME_ARM_QPOS, compile_scene, robot_index
    from lerobot_ag2manip.sim.tasks import get_task

    rows = []
    for detail, shadows, samples in ((1.0, True, 4), (1.0, False, 0), (DEFAULT_MESH_DETAIL, False, 0)):
        model = compile_scene(get_task(task).scene, mesh_detail=detail)
        model.vis.quality.offsamples = samples
        model.vis.quality.shadowsize = 4096 if shadows else 0
        model.light_castshadow[:] = shadows  # the workspace light casts none by default
        data = mujoco.MjData(model)
        data.qpos[robot_index(model).arm_qpos] = HOME_ARM_QPOS
        mujoco.mj_forward(model, data)
        renderer = mujoco.Renderer(model, 128, 128)

        def frame(renderer=renderer, data=data, shadows=shadows):
            renderer.update_scene(data, camera="left")
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            renderer.render()

        n = 10 if shadows else 100
        rows.append(
            {
                "mesh_detail": detail,
                "shadows": shadows,
                "multisamples": samples,
                "frames_s": _rate(frame, n, repeats),
            }
        )
        renderer.close()
    for row in rows:
        row["ratio_vs_mujoco_defaults"] = row["frames_s"] / rows[0]["frames_s"]
    return rows


def bench_decode(task: str) -> list[dict]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = Path(tempfile.mkdtemp()) / "rec"
    record(task, 3, out, cameras="front", image_height=128, image_width=128, progress=False)
    rows = []
    for backend in ("pyav", "torchcodec"):
        try:
            dataset = LeRobotDataset(f"local/ag2manip_{task}", root=out, video_backend=backend)
            start = time.perf_counter()
            for i in range(dataset.num_frames):
                dataset[i]
            rows.append(
                {
                    "backend": backend,
                    "frames": dataset.num_frames,
                    "frames_s": dataset.num_frames / (time.perf_counter() - start),
                }
            )
        except Exception as err:  # noqa: BLE001 - torchcodec without FFmpeg: report, do not fail
            rows.append({"backend": backend, "error": str(err)[:200]})
    shutil.rmtree(out.parent)
    return rows


def bench_expert(seeds: int, embodiments: list[str], suboptimal: str | None = None) -> list[dict]:
    rows = []
    for embodiment, task in itertools.product(embodiments, task_names()):
        env = Ag2ManipEnv(task, obs_type="agent_pos", embodiment=embodiment)
        expert = scripted_agent(env, suboptimal=suboptimal)
        start = time.perf_counter()
        results = [run_expert_episode(env, expert, seed) for seed in range(seeds)]
        rows.append(
            {
                "embodiment": embodiment,
                "task": task,
                "seeds": seeds,
                "successes": sum(r["success"] for r in results),
                "median_steps": statistics.median(r["steps"] for r in results),
                "min_steps": min(r["steps"] for r in results),
                "max_steps": max(r["steps"] for r in results),
                "wall_s": time.perf_counter() - start,
            }
        )
        env.close()
    return rows


def bench_record(task: str, episodes: int, embodiment: str) -> dict:
    out = Path(tempfile.mkdtemp()) / "rec"
    start = time.perf_counter()
    summary = record(
        task,
        episodes,
        out,
        cameras="front,left,right",
        image_height=128,
        image_width=128,
        progress=False,
        embodiment=embodiment,
    )
    wall = time.perf_counter() - start
    shutil.rmtree(out.parent)
    return {
        "embodiment": embodiment,
        "task": task,
        "episodes": episodes,
        "frames": summary["frames"],
        "cameras": 3,
        "px": 128,
        "successes": summary["successes"],
        "wall_s": wall,
        "frames_per_s": summary["frames"] / wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="PickBag")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--record_episodes", type=int, default=20)
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_sim.json"))
    parser.add_argument("--sections", default="steps,expert,record,render_settings,decode")
    parser.add_argument("--embodiments", default="fr3,hand", help="for the expert and record sections")
    args = parser.parse_args()
    embodiments = args.embodiments.split(",")
    sections = {
        "steps": lambda: bench_steps(args.task, args.repeats),
        "expert": lambda: bench_expert(args.seeds, embodiments),
        "suboptimal": lambda: bench_expert(10, embodiments, suboptimal="all"),
        "record": lambda: [bench_record(args.task, args.record_episodes, e) for e in embodiments],
        "render_settings": lambda: bench_render_settings(args.task, args.repeats),
        "decode": lambda: bench_decode(args.task),
    }
    # Sections not re-run keep their previous numbers, so one section can be refreshed alone.
    results = json.loads(args.output.read_text()) if args.output.is_file() else {}
    results["machine"] = {"cpus": os.cpu_count(), "mujoco": mujoco.__version__, "numpy": np.__version__}
    for name in args.sections.split(","):
        results[name] = sections[name]()
        for row in results[name]:
            print(name, {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
