"""franky-sim's libfranka-protocol server as a managed subprocess: dry runs and tests with no robot."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

SERVER_NICE = -10  # where permitted (root, CAP_SYS_NICE); otherwise the server runs at the caller's


def _ahead_of_other_work() -> None:
    """The simulated arm's 1 kHz loop stands for the FR3's own controller, which no process on the
    workstation slows down: ahead of the machine's other work where the OS permits, so that a busy machine
    (a training beside it, the tests' second worker) delays the arm's clock less."""
    try:
        os.nice(SERVER_NICE)
    except PermissionError:
        pass


class FrankySimServer:
    """``with FrankySimServer("127.0.0.2") as ip: FrankaFR3(FrankaFR3Config(ip=ip))...``

    The server is started in a process session of its own and killed by that id on exit, so nothing it
    spawns outlives it. Bind it to a loopback address only.
    """

    def __init__(self, ip: str = "127.0.0.2", start_timeout_s: float = 60.0):
        if not ip.startswith("127."):
            raise ValueError(f"ip={ip!r}: franky-sim is served on loopback addresses (127.x.x.x) only")
        self.ip, self.start_timeout_s = ip, start_timeout_s
        self.process: subprocess.Popen | None = None

    def start(self) -> str:
        executable = Path(sys.executable).parent / "franky-sim"
        command = str(executable) if executable.exists() else shutil.which("franky-sim")
        if command is None:
            raise FileNotFoundError("franky-sim is not installed: pip install franky-sim")
        self.process = subprocess.Popen(
            [command, "-s", "mujoco", "--hostname", self.ip],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_ahead_of_other_work,
        )
        ready = threading.Event()

        def watch(stream):
            for line in stream:  # keep draining so the server never blocks on a full pipe
                if "Connect to the server" in line:
                    ready.set()

        threading.Thread(target=watch, args=(self.process.stdout,), daemon=True).start()
        if not ready.wait(self.start_timeout_s):
            self.stop()
            raise RuntimeError(f"franky-sim on {self.ip} did not start within {self.start_timeout_s:.0f} s")
        return self.ip

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
        if self.process is not None:
            self.process.wait(10)

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
