"""A scripted proxy policy that reads the simulator's state: the reference the learned policy is compared to
in tests and benchmarks (a privileged controller, never a training signal).

Exploration: fly to the best grasp. Interaction: a PD law on the object state toward the task's solved state,
turned into a force at the grasp (through the grasp point's Jacobian for a hinge or slide; directly on the
centre of mass for a free object, whose weight the env carries). With the env's release action, a free
object is let go once its centre of mass is within ``release_within`` of the solved state.
"""

from __future__ import annotations

import mujoco
import numpy as np

from lerobot_ag2manip.proxy.env import EXPLORATION, INTERACTION, RELEASED, ProxyEnv
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory, record_rollout


class ScriptedProxy:
    """``act(env) -> (A,)`` action in [-1, 1] (the env's action size). ``grasp``: which grasp to fly to
    (default: the best)."""

    def __init__(
        self,
        grasp: int = 0,
        joint_gain: float = 8.0,
        position_gain: float = 80.0,
        release_within: float = 0.01,
    ):
        self.grasp, self.joint_gain, self.position_gain = grasp, joint_gain, position_gain
        self.release_within = release_within

    def act(self, env: ProxyEnv) -> np.ndarray:
        action = self._move(env)
        if not env.settings.release_steps:
            return action
        return np.append(action, 1.0 if self._lets_go(env) else -1.0)

    def _lets_go(self, env: ProxyEnv) -> bool:
        if env.phase != INTERACTION or not env.attachable[env.grasps[env.grasp_index].body]:
            return False
        return bool(np.linalg.norm(env.solved_state - env.object_state()) <= self.release_within)

    def _move(self, env: ProxyEnv) -> np.ndarray:
        m, d, s = env.model, env.data, env.settings
        if env.phase == RELEASED:
            return np.zeros(3)
        if env.phase == EXPLORATION:
            offset = env.grasp_positions()[self.grasp] - env.sphere_position()
            return np.clip(offset / s.max_delta, -1.0, 1.0)
        grasp = env.grasps[env.grasp_index]
        body = m.body(grasp.body).id
        joint = m.body_jntadr[body]
        target, state = env.solved_state, env.object_state()
        if m.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE:
            dof = m.jnt_dofadr[joint]
            velocity = d.qvel[dof : dof + 3]
            # The env carries (a share of) the weight and damps the motion (velocity ~ force / carry_damping);
            # the rest of the weight is held up here.
            weight = (1.0 - s.carry_gravcomp) * m.body_mass[body] * -m.opt.gravity
            force = self.position_gain * (target - state) - 2.0 * velocity + weight
            return np.clip(force / s.max_force, -1.0, 1.0)
        dof = m.jnt_dofadr[joint]
        index = env.objects.joint_names.index(m.joint(joint).name)
        error = target[index] - state[index]
        jac = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jac, None, env.grasp_positions()[env.grasp_index], body)
        direction = jac[:, dof] / max(np.linalg.norm(jac[:, dof]), 1e-9)
        drive = np.clip(self.joint_gain * error - 0.5 * d.qvel[dof], -1.0, 1.0)
        return direction * drive


def run_scripted_episode(env: ProxyEnv, seed: int, policy: ScriptedProxy | None = None) -> list[dict]:
    """One episode; the per-step infos (with reward images when the env renders them)."""
    policy = policy or ScriptedProxy()
    env.reset(seed=seed)
    infos = []
    for _ in range(env.settings.episode_steps):
        _, _, _, truncated, info = env.step(policy.act(env))
        infos.append(info)
        if truncated:
            break
    return infos


def scripted_trajectory(env: ProxyEnv, seed: int, policy: ScriptedProxy | None = None) -> ProxyTrajectory:
    """One scripted episode as a proxy trajectory: the privileged reference input of retargeting."""
    policy = policy or ScriptedProxy()
    return record_rollout(env, lambda _: policy.act(env), seed, {"policy": "scripted"})
