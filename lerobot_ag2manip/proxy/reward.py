"""The reward of the proxy agent, computed batch-wise across a vector of ``ProxyEnv``s.

Every env renders its agent-free reward image inside ``step`` (``info["reward_image"]``, taken before an
auto-reset, so the last step of an episode is scored on its own frame); the wrapper encodes all of them in
one forward pass and applies ``visual_reward`` toward the goal embedding, with beta = S(z_0, z_g) from each
episode's own start image. An env whose objects did not move since its last image sends ``None`` and its
last embedding is reused (while the sphere explores, most frames are the start image again).

A frame in which a moving body has left the bounds (the proxy's workspace box, or the reward camera's view)
is scored as the worst the transform gives (``out_of_bounds="worst"``, -1 for ``shaped`` and ``authors``):
the picture of a block carried off the table, or far down it, looks closer to the goal than its start does
(the block is gone from where it started), and PPO climbed that share instead of finding the goal (the
novel PushBlock, BENCHMARKS.md "New tasks"); no robot could reach such a state anyway.

``reach_shaping`` (c, off by default) adds the potential-based term gamma Phi(s') - Phi(s) with Phi = -c times
how far the sphere is outside the nearest interactable region (``ProxyEnv.reach_gap``): a slope during the
reach, where the picture does not change, that leaves the optimal policies as they are (Ng et al., 1999).

``effort_cost`` (c, off by default) subtracts c (|F| / F_max)^2 for the force the sphere applies while it
holds an object (``info["effort"]``): an effort, as a hand spends, so that where the picture no longer
improves the cheapest course is to stop pushing. Without it a learned MoveBasket proxy kept sliding the
basket about inside its zone (0.13-0.36 m/s at the end, where the task wants it at rest).

``reward="oracle"`` is a diagnostic only: the same Eq. 4 transform applied to the object's task-space state
(joint values, free-body centres) against the solved state, with no image involved.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from lerobot_ag2manip.encoder.modeling_encoder import AgentAgnosticEncoder
from lerobot_ag2manip.encoder.objectives import REWARDS, check_goal_differs, visual_reward

PROXY_REWARDS = (*REWARDS, "oracle")
PRECISIONS = ("auto", "bf16", "fp32")
OUT_OF_BOUNDS = ("worst", "image")
OUT_OF_BOUNDS_REWARD = -1.0  # the infimum of the shaped and the authors' transforms (progress -> -inf)
DEFAULT_PRECISION = "fp32"  # the same course of PPO on every CPU kind measured (TrainProxyConfig)


def resolve_precision(precision: str) -> str:
    """``auto``: bf16 autocast where the CPU computes bf16 natively (AVX-512 BF16 or AMX: 1.35-2.15x the
    fp32 rate there), fp32 elsewhere (an AVX2 CPU emulates bf16 at about 1/6.6 of its fp32 rate)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r}: expected one of {PRECISIONS}")
    if precision == "auto":
        return "bf16" if torch.ops.mkldnn._is_mkldnn_bf16_supported() else "fp32"
    return precision


def embed(
    encoder: AgentAgnosticEncoder, images: np.ndarray, precision: str = DEFAULT_PRECISION
) -> torch.Tensor:
    """(N, K) float32 embeddings of uint8 images (N, S, S, 3), under bf16 autocast where ``precision``
    resolves to it (``resolve_precision``)."""
    bf16 = resolve_precision(precision) == "bf16"
    # no_grad, not inference_mode: the wrapper updates its start embeddings in place at auto-resets.
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        return encoder.embed(images).float()


class VisualRewardVecEnv(VecEnvWrapper):
    """Replaces the envs' (zero) rewards by the visual reward; ``info["reward"]`` keeps the same value.

    Args:
        venv: a VecEnv of ``ProxyEnv`` (rendering reward images unless ``reward="oracle"``).
        encoder: the frozen encoder (``None`` only for the oracle).
        goal_image: (S, S, 3) uint8 at the encoder's input size.
        reward: ``shaped`` (Eq. 4), ``similarity``, ``authors`` or the ``oracle`` diagnostic.
        alpha: Eq. 4's bonus factor for progress past the start.
        precision: ``fp32`` (default), ``bf16`` (autocast; 1.35-2.15x the fp32 encoder rate on an AVX-512
            BF16 CPU, BENCHMARKS.md "Speed" of the proxy agent) or ``auto`` (bf16 where the CPU has it
            natively, see ``resolve_precision``).
        out_of_bounds: ``worst`` (a frame with a moving body out of bounds scores ``OUT_OF_BOUNDS_REWARD``)
            or ``image`` (scored by its picture like any other); see ``score_out_of_bounds``.
        reach_shaping: c of the reach's potential-based term (0: none); see ``reach_rewards``.
        effort_cost: c of the interaction's effort term (0: none); see ``effort_rewards``.
        gamma: PPO's discount, which the potential-based term must use.
    """

    def __init__(
        self,
        venv: VecEnv,
        encoder: AgentAgnosticEncoder | None,
        goal_image: np.ndarray | None,
        reward: str = "shaped",
        alpha: float = 3.0,
        precision: str = DEFAULT_PRECISION,
        out_of_bounds: str = "worst",
        reach_shaping: float = 0.0,
        gamma: float = 0.99,
        effort_cost: float = 0.0,
    ):
        super().__init__(venv)
        if reward not in PROXY_REWARDS:
            raise ValueError(f"reward={reward!r}: expected one of {PROXY_REWARDS}")
        if out_of_bounds not in OUT_OF_BOUNDS:
            raise ValueError(f"out_of_bounds={out_of_bounds!r}: expected one of {OUT_OF_BOUNDS}")
        self.out_of_bounds = out_of_bounds
        self.reach_shaping, self.gamma, self.effort_cost = reach_shaping, gamma, effort_cost
        self.precision = resolve_precision(precision)
        self.reward, self.alpha = reward, alpha
        self.encoder = encoder
        self.frames_encoded = 0
        self.z_goal = None
        if reward != "oracle":
            if encoder is None or goal_image is None:
                raise ValueError(f"reward={reward!r} needs an encoder and a goal image")
            self.z_goal = self._embed(goal_image[None])
        self.z_start: torch.Tensor | None = None  # (N, K) each episode's start image
        self.z_last: torch.Tensor | None = None  # (N, K) each env's latest reward image

    def _embed(self, images: np.ndarray) -> torch.Tensor:
        self.frames_encoded += len(images)
        return embed(self.encoder, images, self.precision)

    def reset(self):
        obs = self.venv.reset()
        if self.reward != "oracle":
            self.z_start = self._embed(np.stack(self.venv.env_method("start_image")))
            check_goal_differs(self.z_start, self.z_goal, self.encoder.config.similarity)
            self.z_last = self.z_start.clone()
        return obs

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        if self.reward == "oracle":
            rewards = oracle_rewards(infos, self.alpha)
        else:
            fresh = [k for k, info in enumerate(infos) if info["reward_image"] is not None]
            if fresh:
                self.z_last[fresh] = self._embed(np.stack([infos[k]["reward_image"] for k in fresh]))
            z = self.z_last
            kind = self.encoder.config.similarity
            rewards = visual_reward(z, self.z_start, self.z_goal.expand_as(z), self.reward, self.alpha, kind)
            rewards = score_out_of_bounds(rewards.numpy(), infos, self.reward, self.out_of_bounds)
            done = np.flatnonzero(dones)
            if done.size:  # auto-reset envs start a new episode: their beta changes
                starts = np.stack(self.venv.env_method("start_image", indices=done.tolist()))
                self.z_start[done] = self._embed(starts)
                self.z_last[done] = self.z_start[done]
        rewards = rewards + reach_rewards(infos, self.reach_shaping, self.gamma)
        rewards = rewards + effort_rewards(infos, self.effort_cost)
        for info, r in zip(infos, rewards, strict=True):
            info.pop("reward_image", None)  # the monitor and the rollout buffer need not carry images
            info["reward"] = float(r)
        return obs, rewards.astype(np.float32), dones, infos


def score_out_of_bounds(
    rewards: np.ndarray, infos: list[dict], reward: str, out_of_bounds: str
) -> np.ndarray:
    """(N,) the visual ``rewards`` of N ``ProxyEnv`` step infos, with the frames whose objects left the bounds
    (``ProxyEnv.objects_in_bounds``) scored ``OUT_OF_BOUNDS_REWARD`` under ``out_of_bounds="worst"``
    (``similarity``, the ablation, has no floor: its frames keep their scores)."""
    if out_of_bounds == "image" or reward not in ("shaped", "authors"):
        return rewards
    outside = np.array([not info["objects_in_bounds"] for info in infos])
    return np.where(outside, np.float32(OUT_OF_BOUNDS_REWARD), rewards).astype(rewards.dtype)


def reach_rewards(infos: list[dict], coefficient: float, gamma: float) -> np.ndarray:
    """(N,) gamma Phi(s') - Phi(s) with Phi = -``coefficient`` x the reach gap (m), of N ``ProxyEnv`` step
    infos (zeros when ``coefficient`` is 0)."""
    gaps = np.array([info["reach_gap"] for info in infos], dtype=np.float64).reshape(len(infos), 2)
    return (coefficient * (gaps[:, 0] - gamma * gaps[:, 1])).astype(np.float32)


def effort_rewards(infos: list[dict], coefficient: float) -> np.ndarray:
    """(N,) -``coefficient`` x (|F| / F_max)^2 of N ``ProxyEnv`` step infos (zeros while exploring)."""
    return (-coefficient * np.array([info["effort"] for info in infos], dtype=np.float64)).astype(np.float32)


def oracle_rewards(infos: list[dict], alpha: float) -> np.ndarray:
    """(N,) Eq. 4 on the object's task-space state instead of embeddings (``ProxyEnv`` step infos): the
    diagnostic ``oracle`` reward."""
    state, start, solved = (
        torch.as_tensor(np.stack([info[key] for info in infos]))
        for key in ("object_state", "start_state", "solved_state")
    )
    return visual_reward(state, start, solved, "shaped", alpha).numpy()
