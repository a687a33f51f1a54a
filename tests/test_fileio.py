"""The shared output rules: what an output dir may hold before a run starts, resumes or replaces it."""

import json
import os
import subprocess
import sys

import pytest

from lerobot_ag2manip.fileio import advisory_lock, previous_run


def test_previous_run_starts_resumes_or_replaces_only_what_it_may(tmp_path):
    out = tmp_path / "run"
    rules = {"what": "recording", "summary": "summary.json", "identity": {"task": "PickBag", "fps": 10}}
    assert previous_run(out, resume=False, overwrite=False, **rules) == {}  # absent: a fresh start
    out.mkdir()
    assert previous_run(out, resume=False, overwrite=False, **rules) == {}  # empty: a fresh start too
    with pytest.raises(FileNotFoundError, match="holds no recording to resume"):
        previous_run(out, resume=True, overwrite=False, **rules)
    with pytest.raises(ValueError, match="contradict each other"):
        previous_run(out, resume=True, overwrite=True, **rules)
    (out / "notes.txt").write_text("somebody else's")
    with pytest.raises(FileExistsError, match="is not a recording .no summary.json.; refusing to replace it"):
        previous_run(out, resume=False, overwrite=True, **rules)
    with pytest.raises(FileExistsError, match="exists and is not empty: pass --resume, --overwrite"):
        previous_run(out, resume=False, overwrite=False, **rules)
    with pytest.raises(FileNotFoundError, match="has no summary.json; it is not a finished recording"):
        previous_run(out, resume=True, overwrite=False, **rules)
    (out / "summary.json").write_text(json.dumps({"task": "PickBag", "fps": 10, "episodes": 3}))
    assert previous_run(out, resume=True, overwrite=False, **rules)["episodes"] == 3
    assert previous_run(out, resume=False, overwrite=True, **rules) == {}  # a finished one may be replaced
    with pytest.raises(ValueError, match="was made with fps=10, not 30"):
        previous_run(out, resume=True, overwrite=False, **{**rules, "identity": {"fps": 30}})
    older = {**rules, "identity": {"embodiment": "fr3"}, "defaults": {"embodiment": "fr3"}}
    assert previous_run(out, resume=True, overwrite=False, **older)["embodiment"] == "fr3"
    nested = {"retarget": {"speed": 1.2, "max_joint_acceleration": None}}
    with_field = {**rules, "identity": nested, "defaults": {"retarget": {"max_joint_acceleration": None}}}
    (out / "summary.json").write_text(json.dumps({"retarget": {"speed": 1.2}}))  # made before the field
    assert previous_run(out, resume=True, overwrite=False, **with_field)["retarget"] == nested["retarget"]
    other = {**with_field, "identity": {"retarget": {"speed": 1.2, "max_joint_acceleration": 7.0}}}
    with pytest.raises(ValueError, match="was made with retarget.max_joint_acceleration=None, not 7.0"):
        previous_run(out, resume=True, overwrite=False, **other)


def test_an_advisory_lock_names_its_live_holder_and_is_free_once_the_holder_is_killed(tmp_path):
    lock = tmp_path / "cell.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path; "
         "from lerobot_ag2manip.fileio import advisory_lock\n"
         "with advisory_lock(Path(sys.argv[1])):\n    print('held', flush=True); time.sleep(60)", str(lock)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with advisory_lock(lock) as other:
            assert other == str(holder.pid)
    finally:
        holder.kill()
        holder.wait()
    with advisory_lock(lock) as other:
        assert other is None
        assert lock.read_text() == str(os.getpid())
