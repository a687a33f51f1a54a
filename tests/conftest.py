import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

import pytest  # noqa: E402
from own_task import write_own_task  # noqa: E402


@pytest.fixture(scope="session")
def own_task_cache(tmp_path_factory):
    """``AG2MANIP_CACHE`` for runs of the own task: its grasps are detected once per session."""
    return tmp_path_factory.mktemp("own-task-cache")


@pytest.fixture(scope="session")
def own_task(tmp_path_factory):
    """The YAML of a valid task of one's own (``own_task.write_own_task``), in one folder for the session so
    that its grasp cache key stays the same."""
    return write_own_task(tmp_path_factory.mktemp("own-task"))
