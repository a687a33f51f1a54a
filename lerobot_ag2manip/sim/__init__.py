"""The simulated world: four Franka FR3 tasks as MuJoCo scenes, gymnasium envs and a LeRobot EnvConfig."""

import gymnasium as gym

from lerobot_ag2manip.sim.tasks import get_task, task_names

GYM_NAMESPACE = "Ag2Manip"


def gym_id(task: str) -> str:
    return f"{GYM_NAMESPACE}/{task}-v0"


def proxy_gym_id(task: str) -> str:
    return f"{GYM_NAMESPACE}Proxy/{task}-v0"


def register_envs() -> None:
    """Register ``Ag2Manip/<Task>-v0`` (the FR3) and ``Ag2ManipProxy/<Task>-v0`` (the proxy agent, which
    truncates its own episodes) for every known task (idempotent)."""
    for name in task_names():
        if gym_id(name) not in gym.registry:
            gym.register(
                id=gym_id(name),
                entry_point="lerobot_ag2manip.sim.env:Ag2ManipEnv",
                kwargs={"task": name},
                max_episode_steps=get_task(name).episode_steps,
            )
        if proxy_gym_id(name) not in gym.registry:
            gym.register(
                id=proxy_gym_id(name),
                entry_point="lerobot_ag2manip.proxy.env:ProxyEnv",
                kwargs={"task": name},
            )


register_envs()
