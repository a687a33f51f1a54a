import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")
# pytest-xdist runs one worker per core: each worker's torch (and the processes it starts) gets its share of
# the cores, not all of them, or the workers' thread pools fight over the same cores.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    _share = max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ.setdefault("OMP_NUM_THREADS", str(_share))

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


# The modules that take longest, longest first (measured, `--durations=0`): xdist hands whole modules
# (`--dist loadfile`, so that module fixtures are built once) to the workers in this order, and a long module
# that starts last would leave one core idle at the end.
LONG_MODULES = (
    "test_learn.py",
    "test_proxy.py",
    "test_retarget.py",
    "test_encoder.py",
    "test_lerobot_integration.py",
    "test_awr_policy.py",
    "test_franka_fr3.py",
)


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.name
        return LONG_MODULES.index(name) if name in LONG_MODULES else len(LONG_MODULES)

    items.sort(key=rank)  # stable: the tests of a module keep their order
