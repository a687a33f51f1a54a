"""The FR3 plugin's tests against franky-sim on loopback: a server per module, and the helpers that stream
targets to the arm (tests/test_franka_fr3.py, tests/test_franka_fr3_tracking.py)."""

import itertools
import os
import time

import numpy as np
import pytest

from lerobot_ag2manip.robots.franka_fr3 import FrankaFR3, FrankaFR3Config
from lerobot_ag2manip.robots.franka_fr3.sim_server import FrankySimServer
from lerobot_ag2manip.sim.env import ACTION_NAMES

# One /24 of loopback per pytest-xdist worker (test_replay_record keeps 127.0.1.x): two modules that start
# servers never share an address, whichever workers run them.
_SUBNET = 10 + int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
_hosts = itertools.count(20)


def start_server() -> FrankySimServer:
    server = FrankySimServer(f"127.0.{_SUBNET}.{next(_hosts)}")
    server.start()
    return server


@pytest.fixture(scope="module")
def server_ip():
    server = start_server()
    yield server.ip
    server.stop()


@pytest.fixture
def robot(server_ip):
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip))
    robot.connect()
    yield robot
    robot.disconnect()


def action_from(obs: dict, **changes) -> dict:
    """``obs``'s action (every commanded joint where it is), with ``changes`` (``fr3_joint1=...``)."""
    action = {name: obs[name] for name in ACTION_NAMES}
    action.update({f"{k}.pos": v for k, v in changes.items()})
    return action


def tick(robot, action, hz=20.0):
    start = time.perf_counter()
    sent = robot.send_action(action)
    time.sleep(max(0.0, 1.0 / hz - (time.perf_counter() - start)))
    return sent


def arm(obs: dict) -> np.ndarray:
    return np.array([obs[name] for name in ACTION_NAMES[:7]])


def arm_action(obs: dict, q: np.ndarray) -> dict:
    """``obs``'s action with the arm's 7 joint targets set to ``q``."""
    return action_from(obs, **{name[: -len(".pos")]: v for name, v in zip(ACTION_NAMES[:7], q, strict=True)})


def settle(robot, seconds: float = 0.5):
    """Wait ``seconds`` of the arm's clock."""
    until = robot.controller_time_s + seconds
    while robot.controller_time_s < until:
        time.sleep(0.02)


def joints_at_rest(server_ip: str) -> np.ndarray:
    """The arm's joints at rest, as a fresh client reads them (the server keeps its state between clients):
    read after 0.5 s of the arm's clock, for franky-sim's joint controller to catch up with the command."""
    robot = FrankaFR3(FrankaFR3Config(ip=server_ip))
    robot.connect()
    try:
        settle(robot)
        obs = robot.get_observation()
    finally:
        robot.disconnect()
    return arm(obs)
