"""LeRobot's own ``lerobot-train`` and ``lerobot-eval``, run as they are (their console scripts' ``main``,
in a child process), their logs kept in a file and their progress shown as one bar."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from lerobot_ag2manip.fileio import normal_scheduling

TRAIN_MODULE = "lerobot.scripts.lerobot_train"  # what the lerobot-train console script runs
EVAL_MODULE = "lerobot.scripts.lerobot_eval"  # what the lerobot-eval console script runs
_TRAIN_LOG_LINE = re.compile(r"step:\S+ smpl:\S+ .*?loss:(\S+)")
_EVAL_BATCH = re.compile(r"Stepping through eval batches:\s*\d+%\|[^|]*\|\s*(\d+)/(\d+)")


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a LeRobot child process: offline unless the user asked otherwise."""
    env = {**os.environ, "WANDB_MODE": "disabled", "TQDM_MININTERVAL": "1"}
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("MUJOCO_GL", "egl")
    env.update(extra or {})
    return env


def run_command(
    command: list[str],
    log: Path,
    on_output: Callable[[str], None] = lambda line: None,
    env: dict[str, str] | None = None,
) -> None:
    """``command`` with stdout and stderr into ``log``; ``on_output`` sees every line (and every tqdm
    redraw). Raises with the log's last lines when the process fails."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "wb") as sink:
        sink.write(("$ " + " ".join(command) + "\n").encode())
        normal_scheduling()  # the child inherits this thread's policy: never a video encoder's real-time one
        process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env or child_env()
        )
        carry = ""
        try:
            for chunk in iter(lambda: process.stdout.read1(1 << 16), b""):
                sink.write(chunk)
                sink.flush()
                *lines, carry = re.split(r"[\r\n]", carry + chunk.decode(errors="replace"))
                for line in lines:
                    on_output(line)
        except BaseException:
            process.kill()
            raise
        finally:
            process.wait()
    if process.returncode != 0:
        name = Path(command[0]).name if command[1:2] != ["-m"] else command[2]
        tail = " | ".join(line.strip() for line in log.read_text(errors="replace").splitlines()[-5:])
        raise RuntimeError(f"{name} failed (exit {process.returncode}): {tail[-600:]} (full log: {log})")


def run_module(
    module: str,
    args: list[str],
    log: Path,
    on_output: Callable[[str], None] = lambda line: None,
    env: dict[str, str] | None = None,
) -> None:
    """``python -m module args`` through ``run_command``."""
    run_command([sys.executable, "-m", module, *args], log, on_output, env)


def lerobot_train(
    args: list[str],
    log: Path,
    steps: int,
    log_freq: int,
    first_step: int = 0,
    torch_threads: int | None = None,
) -> None:
    """``lerobot-train args``; the bar counts optimisation steps from LeRobot's log lines. ``torch_threads``
    sets the child's OMP_NUM_THREADS unless the user set it (None: torch's default, one per core)."""
    bar = tqdm(total=steps, initial=first_step, desc="lerobot-train", unit="step")

    def progress(line: str) -> None:
        match = _TRAIN_LOG_LINE.search(line)
        if match:
            bar.update(min(log_freq, steps - bar.n))
            bar.set_postfix(loss=match.group(1))

    threads = os.environ.get("OMP_NUM_THREADS", None if torch_threads is None else str(torch_threads))
    env = child_env(None if threads is None else {"OMP_NUM_THREADS": threads})
    try:
        run_module(TRAIN_MODULE, args, log, progress, env)
        bar.update(steps - bar.n)
    finally:
        bar.close()


def lerobot_eval(args: list[str], log: Path, episodes: int, batch_size: int) -> None:
    """``lerobot-eval args``; the bar counts episodes, a batch of envs at a time."""
    bar = tqdm(total=episodes, desc="lerobot-eval", unit="episode")

    def progress(line: str) -> None:
        match = _EVAL_BATCH.search(line)
        if match:
            bar.update(min(int(match.group(1)) * batch_size, episodes) - bar.n)

    try:
        run_module(EVAL_MODULE, args, log, progress)
        bar.update(episodes - bar.n)
    finally:
        bar.close()
