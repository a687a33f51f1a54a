"""What a process pays before its first step, and what an agent mask costs per recorded frame.

Measures, in one run on this machine:
  1. building an FR3 scene (``Ag2ManipEnv``) in a fresh process, with an empty mesh cache (the FR3's OBJ
     meshes parsed and simplified, as every process did before the cache) and with the cache filled (read
     back from ``$AG2MANIP_CACHE/meshes``); each of lerobot-eval's env workers is such a process;
  2. an agent mask of one camera: the shipped ``geom_ids`` (object type compared with a plain int) next to
     the same expression with MuJoCo's pybind enum (numpy then compares pixel by pixel in Python, as the code
     did before), on the same segmentation render; the RGB render of that camera beside them;
  3. lerobot-eval's env workers: LeRobot's ``make_env`` with an AsyncVectorEnv of N workers (forkserver) and
     its first reset, in a fresh process, with the forkserver preloading the package (the shipped default)
     and with the preload emptied (every worker imports everything itself, as before);
  4. what a console script pays after its last line (``exit``): a process that imported the script's module
     ends normally (as before) or through ``console_script``'s exit, which stops collecting garbage object
     by object (the shipped default); seconds from its last write to its end.
Interleaved repeats, medians (these machines are noisy). ``--sections`` runs some; the JSON keeps the others.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_startup.py --output benchmarks/results_startup.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lerobot_ag2manip  # noqa: F401  first: it sets MUJOCO_GL=egl before anything imports mujoco

# isort: split
import mujoco
import numpy as np

from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.render import geom_ids

BUILD = (
    "import time\n"
    "from lerobot_ag2manip.sim.env import Ag2ManipEnv\n"
    "start = time.perf_counter()\n"
    "env = Ag2ManipEnv({task!r}, 'left', 96, 96)\n"
    "print(time.perf_counter() - start)\n"
)


def build_seconds(task: str, cache: Path) -> float:
    """Seconds to build the scene in a fresh process (imports excluded) with ``cache`` as AG2MANIP_CACHE."""
    env = {**os.environ, "AG2MANIP_CACHE": str(cache), "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", BUILD.format(task=task)], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def bench_build(task: str, repeats: int) -> dict:
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as tmp:
        build_seconds(task, Path(tmp) / "warm")  # fills it
        for i in range(repeats):
            cold.append(build_seconds(task, Path(tmp) / f"cold{i}"))  # a new, empty cache each time
            warm.append(build_seconds(task, Path(tmp) / "warm"))
    return {
        "task": task,
        "cold_s": statistics.median(cold),
        "warm_s": statistics.median(warm),
        "cold_over_warm": statistics.median(cold) / statistics.median(warm),
        "cold_runs": cold,
        "warm_runs": warm,
    }


WORKERS = (
    "import multiprocessing, sys, time\n"
    "def main():\n"
    "    from lerobot.envs.factory import make_env\n"
    "    from lerobot_ag2manip.sim.lerobot_env import Ag2ManipEnvConfig\n"
    "    if {bare}:\n"
    "        multiprocessing.set_forkserver_preload([])\n"
    "    cfg = Ag2ManipEnvConfig(task={task!r}, observation_height=96, observation_width=96)\n"
    "    start = time.perf_counter()\n"
    "    envs = make_env(cfg, n_envs={workers}, use_async_envs=True)['ag2manip'][0]\n"
    "    envs.reset(seed=0)\n"
    "    print(time.perf_counter() - start)\n"
    "    envs.close()\n"
    "if __name__ == '__main__':\n"
    "    main()\n"
)


def bench_workers(task: str, workers: int, repeats: int) -> dict:
    """Seconds from ``make_env`` to the first reset of ``workers`` async env workers, preloaded or not."""
    runs: dict[str, list[float]] = {"preloaded": [], "bare": []}
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "workers.py"  # forkserver workers need a main module they can import
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        for _ in range(repeats):
            for name in runs:
                script.write_text(WORKERS.format(task=task, workers=workers, bare=name == "bare"))
                out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True)
                if out.returncode:
                    raise RuntimeError(f"{name} workers failed: {out.stderr[-2000:]}")
                runs[name].append(float(out.stdout.strip().splitlines()[-1]))
    medians = {name: statistics.median(v) for name, v in runs.items()}
    return {
        "task": task,
        "workers": workers,
        "preloaded_s": medians["preloaded"],
        "bare_s": medians["bare"],
        "bare_over_preloaded": medians["bare"] / medians["preloaded"],
        "runs": runs,
    }


def _ms(fn, n: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return 1e3 * (time.perf_counter() - start) / n


def bench_mask(task: str, repeats: int, n: int = 40) -> dict:
    env = Ag2ManipEnv(task, "left", 96, 96)
    env.reset(seed=0)
    bare = mujoco.Renderer(env.model, 96, 96)  # MuJoCo's own renderer: the raw (H, W, 2) id render
    bare.enable_segmentation_rendering()
    bare.update_scene(env.data, camera="left")
    seg = bare.render()
    bare.close()

    def enum_compare() -> np.ndarray:  # the code before: a pybind enum on the right of the comparison
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != mujoco.mjtObj.mjOBJ_GEOM] = -1
        return ids

    assert np.array_equal(enum_compare(), geom_ids(seg))
    rows = {"geom_ids_ms": [], "enum_compare_ms": [], "agent_mask_ms": [], "rgb_ms": []}
    for _ in range(repeats):
        rows["geom_ids_ms"].append(_ms(lambda: geom_ids(seg), n))
        rows["enum_compare_ms"].append(_ms(enum_compare, n))
        rows["agent_mask_ms"].append(_ms(lambda: env.agent_masks(), n))
        rows["rgb_ms"].append(_ms(lambda: env.images(), n))
    env.close()
    medians = {k: statistics.median(v) for k, v in rows.items()}
    return {
        "task": task,
        "camera": "left",
        "size_px": 96,
        **medians,
        "enum_over_geom_ids": medians["enum_compare_ms"] / medians["geom_ids_ms"],
        "runs": rows,
    }


EXIT_PROBE = (
    "import sys, time\n"
    "import lerobot_ag2manip.scripts.{module}\n"
    "from lerobot_ag2manip.scripts import console_script\n"
    "if {wrapped}:\n"
    "    console_script('probe')(lambda: None)()\n"
    "sys.stderr.write(f'{{time.time()}}\\n')\n"
)


def exit_seconds(module: str, wrapped: bool) -> float:
    """Seconds from a process's last write to its end; it imported ``lerobot_ag2manip.scripts.<module>``."""
    code = EXIT_PROBE.format(module=module, wrapped=wrapped)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return time.time() - float(proc.stderr.strip().splitlines()[-1])


def bench_exit(module: str, repeats: int) -> dict:
    normal, skipped = [], []
    for _ in range(repeats):
        normal.append(exit_seconds(module, wrapped=False))
        skipped.append(exit_seconds(module, wrapped=True))
    return {
        "script_module": module,
        "normal_exit_s": statistics.median(normal),
        "console_script_exit_s": statistics.median(skipped),
        "ratio_normal_vs_console_script": statistics.median(normal) / statistics.median(skipped),
        "runs": {"normal": normal, "console_script": skipped},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default="PushDrawer,PickBag")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", default="2,10", help="lerobot-eval batch sizes of the workers section")
    parser.add_argument("--sections", default="build,mask,workers,exit")
    parser.add_argument("--exit_scripts", default="learn,mask,pretrain", help="script modules (exit)")
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_startup.json"))
    args = parser.parse_args()
    tasks, sections = args.tasks.split(","), args.sections.split(",")
    results = json.loads(args.output.read_text()) if args.output.is_file() else {}
    machine = {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
    if "build" in sections:
        results["build"] = [bench_build(task, args.repeats) for task in tasks]
    if "mask" in sections:
        results["mask"] = [bench_mask(task, args.repeats) for task in tasks]
    if "workers" in sections:
        counts = [int(n) for n in args.workers.split(",")]
        results["workers"] = [bench_workers(tasks[0], n, args.repeats) for n in counts]
    if "exit" in sections:
        modules = args.exit_scripts.split(",")
        results["exit"] = [bench_exit(module, max(args.repeats, 5)) for module in modules]
    for section in sections:
        results.setdefault("commands", {})[section] = {"command": " ".join(sys.argv), "machine": machine}
    args.output.write_text(json.dumps(results, indent=2))
    for row in results.get("exit", []):
        normal, wrapped = row["normal_exit_s"], row["console_script_exit_s"]
        print(f"{row['script_module']}: exit {normal:.2f} s normally, {wrapped:.2f} s through console_script")
    for row in results.get("workers", []):
        print(f"{row['workers']} workers: {row['preloaded_s']:.1f} s preloaded, {row['bare_s']:.1f} s bare")
    for row in results.get("build", []):
        print(f"{row['task']}: scene build {row['cold_s']:.2f} s cold, {row['warm_s']:.2f} s warm")
    for row in results.get("mask", []):
        print(
            f"{row['task']}: mask {row['agent_mask_ms']:.1f} ms (geom ids {row['geom_ids_ms']:.2f} ms vs "
            f"enum {row['enum_compare_ms']:.2f} ms), rgb {row['rgb_ms']:.1f} ms"
        )


if __name__ == "__main__":
    main()
