import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")
# pytest-xdist runs one worker per core: each worker's torch (and the processes it starts) gets its share of
# the cores, not all of them, or the workers' thread pools fight over the same cores.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    _share = max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ.setdefault("OMP_NUM_THREADS", str(_share))

import fcntl  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
from contextlib import ExitStack, contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from own_task import write_own_task  # noqa: E402

pytest_plugins = ["fr3"]  # the franky-sim server and robot fixtures of the FR3 modules


@pytest.fixture(scope="session")
def run_cache(tmp_path_factory) -> Path:
    """An ``AG2MANIP_CACHE`` root that every worker of this run shares, beside the run's locks (removed with
    them): the built-in tasks' grasps are detected once per run, not once per module that needs them."""
    root = tmp_path_factory.mktemp("run-cache") if _LOCKS is None else _LOCKS / "cache"
    (root / "grasps").mkdir(parents=True, exist_ok=True)
    return root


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
# that starts last would leave one core idle at the end. A module with `alone` tests goes last: an `alone`
# test waits for the other worker's current test to end, which should then be a short one.
LONG_MODULES = (
    "test_learn.py",  # 127 s (2026-12-25, one `-n 2` run: a module's tests and fixtures together)
    "test_retarget.py",  # 110
    "test_awr_policy.py",  # 80
    "test_encoder.py",  # 73
    "test_proxy.py",  # 70
    "test_franka_fr3.py",  # 62
    "test_replay_record.py",  # 55
    "test_lerobot_integration.py",  # 49
    "test_person.py",  # 35
    "test_record.py",  # 31
    "test_task_check.py",  # 23
    "test_inpaint.py",  # 22
)


def pytest_collection_modifyitems(items):
    with_alone = {item.path.name for item in items if item.get_closest_marker("alone")}

    def rank(item):
        name = item.path.name
        if name in with_alone:
            return len(LONG_MODULES) + 1
        return LONG_MODULES.index(name) if name in LONG_MODULES else len(LONG_MODULES)

    items.sort(key=rank)  # stable: the tests of a module keep their order


# A test marked `alone` (the FR3 tests that move the arm along a path: franky-sim's arm runs a 1 kHz loop on
# wall time, standing for the robot's own controller) runs while the other workers wait, since their load
# made the simulated arm end 2.7 rad off in a replay. Two locks, so that the waiting test is not starved: a
# turnstile every test passes through, and the machine lock, shared by ordinary tests and held exclusively
# by an `alone` one.
# The lock folder is made by the controlling process, handed to the workers it starts, and removed at its end.
_LOCKS_ENV = "AG2MANIP_TEST_LOCKS"
_IN_WORKER = "PYTEST_XDIST_WORKER" in os.environ and _LOCKS_ENV in os.environ
_LOCKS = Path(os.environ[_LOCKS_ENV]) if _IN_WORKER else None


def pytest_configure(config):
    if not hasattr(config, "workerinput"):
        os.environ[_LOCKS_ENV] = tempfile.mkdtemp(prefix="ag2manip-tests-")


def pytest_unconfigure(config):
    if not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ.pop(_LOCKS_ENV), ignore_errors=True)


@contextmanager
def _flock(name: str, mode: int):
    with open(_LOCKS / name, "a") as handle:
        fcntl.flock(handle, mode)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextmanager
def machine_alone():
    """Hold the machine for the block: every other worker waits before its next test."""
    if _LOCKS is None:
        yield
        return
    with _flock("turnstile", fcntl.LOCK_EX), _flock("machine", fcntl.LOCK_EX), _holding():
        yield


_NEXT_IS_ALONE = pytest.StashKey[bool]()
_alone_hold: ExitStack | None = None  # the machine, held from an `alone` test through the ones right after it


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    item.stash[_NEXT_IS_ALONE] = nextitem is not None and nextitem.get_closest_marker("alone") is not None
    yield


@pytest.fixture(autouse=True)
def _share_the_machine(request):
    global _alone_hold
    if _LOCKS is None:
        yield
        return
    if request.node.get_closest_marker("alone"):
        # Kept until the last of consecutive `alone` tests: released between them, the machine went to the
        # other worker's next test, which the following one then waited for (19 s in one CI run).
        if _alone_hold is None:
            _alone_hold = ExitStack()
            _alone_hold.enter_context(machine_alone())
        try:
            yield
        finally:
            if not request.node.stash.get(_NEXT_IS_ALONE, False):
                _alone_hold.close()
                _alone_hold = None
        return
    with _sharing_the_machine():
        yield


@contextmanager
def _sharing_the_machine():
    with _flock("turnstile", fcntl.LOCK_EX):
        pass  # an `alone` test waiting or running holds it
    with _flock("machine", fcntl.LOCK_SH), _holding():
        yield


_held = False  # this worker holds the machine lock (a second flock of it here would wait on this one)


@contextmanager
def _holding():
    global _held
    _held = True
    try:
        yield
    finally:
        _held = False


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    """A module or session fixture is set up before a test's lock is taken, and some are the heaviest work
    of a run (a recording, whose AV1 encoder thread runs at real-time priority): they share the machine
    like a test, so that none runs beside an `alone` test."""
    if _LOCKS is None or fixturedef.scope == "function" or _held:
        yield
        return
    with _sharing_the_machine():
        yield
