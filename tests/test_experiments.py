"""The experiment scripts' cells (``benchmarks/experiment_proxy.py``, the Table I analog): claimed by one run
at a time, run once, resumed where a run stopped, refused when made with other flags, tabulated from disk."""

import json
import os
import sys
from pathlib import Path

from cli import run_cli

from lerobot_ag2manip.fileio import advisory_lock

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "experiment_proxy.py"
sys.path.insert(0, str(SCRIPT.parent))
from experiment_proxy import carry_converged  # noqa: E402  the script's tabulation, on rows made here


def test_table1_cells_are_claimed_run_once_resumed_and_tabulated(tmp_path, run_cache, monkeypatch):
    monkeypatch.setenv("AG2MANIP_CACHE", str(run_cache))
    runs = tmp_path / "runs"
    tiny = [
        "python", str(SCRIPT), f"--runs_dir={runs}", "--variants=oracle", "--seeds=0", "--total_steps=160",
        "--learning_factor=1", "--eval_episodes=1", "--retarget_episodes=0",
        "--cell_flags=--ppo.n_envs=4 --proxy.episode_steps=20",
        f"--output={tmp_path / 'table1.json'}", f"--figure={tmp_path / 'table1.png'}",
        f"--rollouts={tmp_path / 'rollouts.png'}",
    ]  # fmt: skip
    with advisory_lock(runs / "oracle" / "CloseCabinet-left-0.lock") as holder:  # another run's cell
        assert holder is None
        proc = run_cli([*tiny, "--tasks=PushDrawer,CloseCabinet"], cwd=tmp_path)
    assert f"[skip] oracle/CloseCabinet-left-0: claimed by another run (pid {os.getpid()})" in proc.stdout
    cell = runs / "oracle" / "PushDrawer-left-0"
    result = json.loads((tmp_path / "table1.json").read_text())
    assert [(r["variant"], r["task"], r["steps"]) for r in result["rows"]] == [("oracle", "PushDrawer", 160)]
    assert "| oracle | left | 0 % (1) | — | — | — | — |" in result["table"]
    assert (tmp_path / "table1.md").is_file() and (tmp_path / "table1.png").is_file()
    trained = (cell / "train.log").stat().st_mtime_ns

    # A run stopped after the proxy's training (no cell.json): the next one finishes the cell, training
    # nothing again; then the finished cell is read, not rerun.
    (cell / "cell.json").unlink()
    proc = run_cli([*tiny, "--tasks=PushDrawer"], cwd=tmp_path)
    assert "[run ] oracle/PushDrawer-left-0" in proc.stdout and (cell / "cell.json").is_file()
    assert (cell / "train.log").stat().st_mtime_ns == trained
    finished = (cell / "cell.json").stat().st_mtime_ns
    proc = run_cli([*tiny, "--tasks=PushDrawer"], cwd=tmp_path)
    assert "[skip] oracle/PushDrawer-left-0\n" in proc.stdout
    assert (cell / "cell.json").stat().st_mtime_ns == finished

    # Another budget in the same runs dir would mix two tables: refused, naming the cell.
    proc = run_cli([*tiny, "--tasks=PushDrawer", "--total_steps=320"], cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "oracle/PushDrawer-left-0 was made with" in proc.stderr

    # A fix's cells against another table's, paired by seed: here the table against itself.
    vs = tmp_path / "vs.json"
    run_cli(
        [*tiny, "--collect_only", f"--baseline={tmp_path / 'table1.json'}", f"--output={vs}"], cwd=tmp_path
    )
    assert "| oracle | left | +0 (1) | — | — | — |" in json.loads(vs.read_text())["table_vs_baseline"]

    # Cells of an earlier table stand in only where they converged within this budget (none did here).
    carry = tmp_path / "carry.json"
    run_cli(
        [*tiny, "--collect_only", f"--carry_converged={tmp_path / 'table1.json'}", f"--output={carry}"],
        cwd=tmp_path,
    )
    assert json.loads(carry.read_text())["carry_check"] == {
        "compared": 0, "reproduced": 0, "differ": [], "carried": 0,
    }  # fmt: skip


def _cell(task: str, seed: int, stopped_by: str, steps: int, budget: int, reward="shaped", camera="left"):
    flags = [f"--reward={reward}", f"--total_steps={budget}", "--learning_factor=1.0", "--eval_episodes=10"]
    return {
        "variant": "ours:shaped", "task": task, "camera": camera, "seed": seed, "flags": flags,
        "stopped_by": stopped_by, "steps": steps, "eval_success_rate": 0.9,
    }  # fmt: skip


def test_a_larger_budget_carries_only_the_earlier_cells_that_converged_within_it():
    here = [_cell("PushDrawer", 0, "success", 10_800, budget=108_000)]
    earlier = [
        _cell("PushDrawer", 0, "success", 10_800, budget=54_000),  # run here too: reproduced
        _cell("CloseCabinet", 0, "success", 9_600, budget=54_000),  # carried
        _cell("MoveBasket", 0, "steps", 54_000, budget=54_000),  # out of budget there: may differ here
        _cell("MoveBasket", 1, "success", 120_000, budget=150_000),  # converged beyond this budget
        _cell("PickBag", 0, "success", 8_400, budget=54_000, reward="authors"),  # another reward
        _cell("PushDrawer", 0, "success", 9_600, budget=54_000, camera="front"),  # a camera not run here
    ]
    carried, check = carry_converged(here, earlier)
    assert [(r["task"], r["seed"], r["carried"]) for r in carried] == [("CloseCabinet", 0, True)]
    assert check == {"compared": 1, "reproduced": 1, "differ": [], "carried": 1}

    # One converged cell that ran differently here: the premise fails, so nothing is carried.
    earlier[0] = _cell("PushDrawer", 0, "success", 12_000, budget=54_000)
    carried, check = carry_converged(here, earlier)
    assert carried == [] and check["differ"] == ["ours:shaped/PushDrawer/left/0"]
    # Nothing to compare: nothing is carried either.
    assert carry_converged(here, earlier[1:])[0] == []
