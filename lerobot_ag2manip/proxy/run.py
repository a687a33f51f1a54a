"""A trained proxy agent (an ``ag2manip-train-proxy`` output directory) as a policy that rolls out
trajectories: what the retargeter replays."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from lerobot_ag2manip.proxy.env import ProxyEnv, ProxySettings
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory, record_rollout


class ProxyRun:
    """A finished ``ag2manip-train-proxy`` output directory as a policy: ``act(obs)`` is the deterministic
    action of the trained PPO policy behind the run's observation normaliser."""

    FILES = ("policy.zip", "vecnormalize.pkl", "summary.json")

    def __init__(self, path: str | Path):
        self.path = Path(path)
        missing = [name for name in self.FILES if not (self.path / name).is_file()]
        if missing:
            raise FileNotFoundError(
                f"proxy run {self.path} lacks {', '.join(missing)}: "
                "expected an ag2manip-train-proxy output_dir"
            )
        summary = json.loads((self.path / "summary.json").read_text())
        config = summary.get("config", {})
        self.task, self.camera, self.seed = summary["task"], summary["camera"], int(summary["seed"])
        proxy = {k: tuple(v) if isinstance(v, list) else v for k, v in config.get("proxy", {}).items()}
        self.settings = ProxySettings(**proxy)
        self.summary = summary
        self.model = PPO.load(self.path / "policy.zip", device="cpu")
        with open(self.path / "vecnormalize.pkl", "rb") as f:
            self.normalizer: VecNormalize = pickle.load(f)

    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(self.normalizer.normalize_obs(obs[None]), deterministic=True)
        return action[0]

    def make_env(self, grasps=None) -> ProxyEnv:
        """A proxy env like the run's (no reward images: retargeting needs none)."""
        return ProxyEnv(
            self.task,
            self.camera,
            settings=self.settings,
            grasps=grasps,
            grasp_seed=self.seed,
            render_reward=False,
        )

    def roll_out(self, env: ProxyEnv, seed: int) -> ProxyTrajectory:
        """One deterministic episode from ``reset(seed)`` as a trajectory."""
        return record_rollout(env, self.act, seed, {"policy": str(self.path)})
