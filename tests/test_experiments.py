"""The experiment scripts' cells (``benchmarks/experiment_proxy.py``, the Table I analog): claimed by one run
at a time, run once, resumed where a run stopped, refused when made with other flags, tabulated from disk."""

import json
import os
from pathlib import Path

from cli import run_cli

from lerobot_ag2manip.fileio import advisory_lock

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "experiment_proxy.py"


def test_table1_cells_are_claimed_run_once_resumed_and_tabulated(tmp_path, run_cache, monkeypatch):
    monkeypatch.setenv("AG2MANIP_CACHE", str(run_cache))
    runs = tmp_path / "runs"
    tiny = [
        "python", str(SCRIPT), f"--runs_dir={runs}", "--variants=oracle", "--seeds=0", "--total_steps=160",
        "--eval_episodes=1", "--retarget_episodes=0", "--cell_flags=--ppo.n_envs=4 --proxy.episode_steps=20",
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
