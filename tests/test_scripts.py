"""Every ``ag2manip-*`` console script ends on bad input in one line on stderr with exit code 2, and keeps
a traceback for a bug (``lerobot_ag2manip.scripts.console_script``)."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from lerobot_ag2manip.errors import DEBUG_ENV, Ag2ManipError
from lerobot_ag2manip.scripts import console_script

BIN = Path(sys.executable).parent
# program -> (flags, a fragment of the one line it must print); the flags are refused before any work.
BAD_INPUT = {
    "ag2manip-annotate": (["--dataset_root=/no/such"], "dataset /no/such is not a LeRobotDataset"),
    "ag2manip-check-task": (["--task_file=t.yaml", "--seeds=0"], "seeds=0: expected >= 1"),
    "ag2manip-convert": (["--input=/no/such"], "input folder /no/such does not exist"),
    "ag2manip-learn": (["--task=OpenFridge"], "unknown task 'OpenFridge'"),
    "ag2manip-mask": (["--input_root=/no/such"], "input /no/such is not a LeRobotDataset"),
    "ag2manip-pretrain": (["--steps=0"], "steps=0"),
    "ag2manip-progress": (["--encoders=ours=./no/such/encoder"], "no/such/encoder does not exist"),
    "ag2manip-record": (["--fps=0"], "fps=0, image_height=128, image_width=128: expected positive integers"),
    "ag2manip-replay-record": (["--dataset_root=/no/such"], "pass --dataset_root=DIR"),
    "ag2manip-retarget": (["--input=/no/such"], "--input=/no/such does not exist"),
    "ag2manip-train-proxy": (["--checkpoint_every=0"], "checkpoint_every=0: expected >= 1 PPO iterations"),
}
# Run as a user runs them, in their own processes: draccus' refusal of a value, and a check's (the other
# scripts share these code paths in-process above; replay-record and check-task run as processes in theirs).
AS_PROCESSES = {
    "ag2manip-train-proxy": BAD_INPUT["ag2manip-train-proxy"],
    "ag2manip-record": (["--task=OpenFridge"], "unknown task 'OpenFridge'"),
}


def _our_scripts() -> dict:
    return {ep.name: ep for ep in entry_points(group="console_scripts") if ep.name.startswith("ag2manip-")}


def test_every_console_script_has_a_bad_input_case():
    assert set(_our_scripts()) == set(BAD_INPUT)


@pytest.mark.parametrize("program", sorted(BAD_INPUT))
def test_a_console_script_names_bad_input_in_one_line(program, tmp_path, monkeypatch, capsys):
    _refuses_in_one_line(program, *BAD_INPUT[program], tmp_path, monkeypatch, capsys)


@pytest.mark.parametrize(
    "flags, fragment",
    [
        (
            ["--encoder.path=default@20"],
            "--encoder.path=default@20 does not load as an encoder: image_size=20",
        ),
        (["--encoder.path=random:x"], "'random:x': expected random or random:SEED, optionally @PX"),
        (["--proxy.release_steps=-1"], "proxy release_steps=-1: expected an int >= 0"),
    ],
)
def test_train_proxy_names_a_bad_encoder_size_or_release_in_one_line(
    flags, fragment, tmp_path, monkeypatch, capsys
):
    _refuses_in_one_line("ag2manip-train-proxy", flags, fragment, tmp_path, monkeypatch, capsys)


def _refuses_in_one_line(program, flags, fragment, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # nothing may be written, and nothing lands in the checkout if it were
    monkeypatch.setattr(sys, "argv", [program, *flags])
    monkeypatch.delenv(DEBUG_ENV, raising=False)
    with pytest.raises(SystemExit) as exit_info:
        _our_scripts()[program].load()()
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{program}: ") and fragment in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_the_console_scripts_answer_in_one_line_as_processes(tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    env.pop(DEBUG_ENV, None)
    procs = {
        program: subprocess.Popen(
            [str(BIN / program), *AS_PROCESSES[program][0]],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for program in AS_PROCESSES
    }  # side by side: each spends its seconds importing
    for program, proc in procs.items():
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 2, err[-2000:]
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"{program}: ") and AS_PROCESSES[program][1] in err, (
            err
        )


def _fails_with(error: BaseException):
    @console_script("ag2manip-probe")
    def main() -> None:
        raise error

    return main


def test_a_run_that_cannot_go_on_says_stopped_with_exit_code_1(capsys):
    with pytest.raises(SystemExit) as exit_info:
        _fails_with(Ag2ManipError("retarget: 1 of 20 episodes;\n  go on with: ..."))()
    assert exit_info.value.code == 1
    assert capsys.readouterr().err == "ag2manip-probe stopped: retarget: 1 of 20 episodes; go on with: ...\n"


def test_a_bug_keeps_its_traceback(monkeypatch):
    monkeypatch.delenv(DEBUG_ENV, raising=False)
    # A ValueError raised outside the package's own checks (here: this test, like a library) is a bug.
    with pytest.raises(ValueError, match="not a check"):
        _fails_with(ValueError("not a check"))()
    with pytest.raises(ZeroDivisionError):
        _fails_with(ZeroDivisionError())()


def test_debug_keeps_the_traceback_of_bad_input(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["ag2manip-record", "--fps=0"])
    monkeypatch.setenv(DEBUG_ENV, "1")
    with pytest.raises(ValueError, match="fps=0"):
        _our_scripts()["ag2manip-record"].load()()


def test_an_interrupt_ends_in_one_line_with_exit_code_130(capsys):
    with pytest.raises(SystemExit) as exit_info:
        _fails_with(KeyboardInterrupt())()
    assert exit_info.value.code == 130 and capsys.readouterr().err == "ag2manip-probe: interrupted\n"


EXIT_CHECK = """
import atexit, gc
from lerobot_ag2manip import scripts
calls, frozen = [], gc.get_freeze_count()
real = scripts.skip_collecting_at_exit
scripts.skip_collecting_at_exit = lambda: calls.append(1) or real()
atexit.register(lambda: print(len(calls), gc.isenabled(), gc.get_freeze_count() > frozen))  # runs last
for _ in range(3):
    scripts.console_script("ag2manip-probe")(lambda: None)()
"""


def test_a_console_script_ends_without_collecting_its_objects_one_by_one():
    """At exit, a script's objects are frozen, not garbage-collected (torch and LeRobot's took 1.3-1.5 s),
    by one handler however often the entry point ran."""
    proc = subprocess.run([sys.executable, "-c", EXIT_CHECK], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["1", "False", "True"]
