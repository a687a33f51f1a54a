"""Flags of ``ag2manip-train-proxy``: the encoder, PPO's hyper-parameters and the run.

Reference hyper-parameters (the authors' code): 128 envs, 75 steps per iteration, 20 epochs, 32 minibatches,
clip 0.2, gamma 0.998, lambda 0.95, lr 3e-4, MLP 3x128 ELU. Re-tuned for 2 CPU cores: 16 envs, 10 epochs,
4 minibatches of 300, gamma 0.99 (the visual reward is dense; a 75-step horizon needs no 0.998).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lerobot_ag2manip.encoder.modeling_encoder import encoder_fingerprint, encoder_or_default
from lerobot_ag2manip.fileio import file_sha256
from lerobot_ag2manip.proxy.env import ProxySettings
from lerobot_ag2manip.proxy.reward import DEFAULT_PRECISION, OUT_OF_BOUNDS, PRECISIONS, PROXY_REWARDS
from lerobot_ag2manip.sim.tasks import get_task


@dataclass
class EncoderSettings:
    """``--encoder.path``: a saved encoder directory (``ag2manip-pretrain``'s ``encoder/``), a Hub id,
    ``random[:SEED]`` (an untrained network: the floor), or unset / ``default``: the shipped encoder."""

    path: str | None = None


def not_an_encoder(path: str | None, err: Exception) -> ValueError:
    """The one line every failure to find or load ``--encoder.path`` reaches the user as."""
    return ValueError(f"--encoder.path={path} does not load as an encoder: {err}")


@dataclass
class PPOSettings:
    """PPO hyper-parameters (stable-baselines3 names); the module docstring has the authors' values."""

    n_envs: int = 16
    n_epochs: int = 10
    minibatches: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    hidden: tuple[int, ...] = (128, 128, 128)

    def __post_init__(self):
        if self.n_envs < 1 or self.n_epochs < 1 or self.minibatches < 1:
            raise ValueError(
                f"ppo n_envs={self.n_envs}, n_epochs={self.n_epochs}, minibatches={self.minibatches}: "
                "expected >= 1"
            )


@dataclass
class TrainProxyConfig:
    """Flags of ``ag2manip-train-proxy``.

    Attributes:
        task: the task (see ``ag2manip-record --help`` for the list).
        camera: the camera whose agent-free image the reward sees (default: the task's ``reward_camera``,
            ``left`` for the built-in tasks).
        seed: seed of PPO, the envs and the grasp detection scene.
        encoder: ``--encoder.path`` (see ``EncoderSettings``); not needed for ``--reward=oracle``.
        reward: ``shaped`` (the paper's Eq. 4, default), ``similarity`` (the ablation), ``authors`` (the
            public code's transform) or ``oracle`` (a state-based diagnostic, never a result).
        alpha: Eq. 4's bonus factor.
        out_of_bounds: how a frame is scored in which a moving body has left the proxy's workspace box or
            the reward camera's view: ``worst`` (the transform's floor, -1; default) or ``image`` (by its
            picture, like any other). A block carried off the table, or far down it, looks a third of the
            way to the goal from the left camera (it is gone from where it started), and PPO climbed that
            share on the novel PushBlock (BENCHMARKS.md, "New tasks").
        reach_shaping: c of a potential-based reward term for the reach, gamma Phi(s') - Phi(s) with Phi = -c
            times how far (m) the sphere is outside the nearest interactable region (0 once attached): it
            slopes the reach, where the picture does not change, and leaves the optimal policies as they
            are. 0 (default) is off.
        effort_cost: c of an effort term, -c (|F| / F_max)^2 per step while the sphere holds an object: the
            cheapest course where the picture no longer improves is then to stop pushing (a learned
            MoveBasket proxy kept sliding the basket about in its zone instead). 0 (default) is off.
        reward_precision: the encoder's: ``fp32`` (default), ``bf16`` autocast or ``auto`` (bf16 where the
            CPU computes it natively, fp32 elsewhere: emulated bf16 is about 6.6x slower). The two give
            slightly different rewards, so PPO takes another course: fp32 is the default because it takes
            the same one on the CPU kinds measured (MoveBasket stopped at 50,400 steps on AVX2 and AVX-512
            BF16 AMD machines; in bf16 on the latter no training episode succeeded by 54,000), at about
            1/1.3 of the native-bf16 loop's rate there.
        goal_image: the goal image (RGB, square; another size is resized to the encoder's input). Default: the
            reward camera's agent-free render of the task's solved state from the ``seed`` scene.
        output_dir: where the policy, the trajectory, the video, the curves and summary.json go.
        total_steps: env steps of training at most, unless the run is still learning (``learning_factor``).
        learning_factor: the budget of a run still learning when it reaches ``total_steps`` (a training
            episode succeeded in the last ``LEARNING_WINDOW`` iterations, and the deterministic evaluation
            did not confirm yet), as a multiple of ``total_steps``: such a run goes on up to
            ``learning_factor * total_steps`` steps (1: off). A run that learned nothing stops at
            ``total_steps``.
        max_minutes: wall-clock budget of training (the run stops after the iteration that exceeds it).
        stop_success_rate: an iteration whose episodes succeed at this share or more triggers the
            deterministic evaluation (1.01 = never); training stops when it confirms (see
            ``confirm_success_rate``).
        confirm_success_rate: the deterministic evaluation's success that confirms a stop: one lucky
            iteration of a stochastic policy is not a learned skill (on an unseen door, one iteration at 100 %
            evaluated at 10 %). Below it PPO goes on, and the next check comes at least ``CONFIRM_GAP``
            iterations later. The confirming evaluation is the run's final one.
        check_every: iterations between deterministic evaluations once any training episode succeeded,
            whatever the training success (0 = only on ``stop_success_rate``). The deterministic policy can
            have the skill long before the stochastic one shows it: MoveBasket's evaluated 100 % at 49,200
            steps, its training iterations 19 %. A check costs about one iteration's time.
        eval_episodes: deterministic evaluation episodes after training.
        checkpoint_every: iterations between checkpoints (``output_dir/checkpoint``); a rerun resumes there.
        resume: continue from ``output_dir/checkpoint`` when it exists.
        proxy: the proxy agent and episode (``--proxy.episode_steps``, ``--proxy.control_hz``, ...).
        ppo: PPO hyper-parameters (``--ppo.n_envs``, ...).
        video_size: side of the rollout video (px).
        device: where the encoder runs (PPO's small MLP stays on the CPU).
        torch_threads: torch's intra-op threads while training (None: torch's default, one per core). One by
            default: the envs render on the other core, and torch's threads spin-wait when the cores are
            busy, which slowed PPO beside another job by an order of magnitude (BENCHMARKS.md, "Threads").
            The thread count changes the float sums, so it is part of a run's exact course.
    """

    task: str = "PushDrawer"
    camera: str | None = None
    seed: int = 0
    encoder: EncoderSettings = field(default_factory=EncoderSettings)
    reward: str = "shaped"
    alpha: float = 3.0
    out_of_bounds: str = "worst"
    reach_shaping: float = 0.0
    effort_cost: float = 0.0
    reward_precision: str = DEFAULT_PRECISION
    goal_image: Path | None = None
    output_dir: Path = Path("outputs/proxy")
    total_steps: int = 150_000
    learning_factor: float = 1.0
    max_minutes: float = 10.0
    stop_success_rate: float = 0.95
    confirm_success_rate: float = 0.8
    check_every: int = 6
    eval_episodes: int = 10
    checkpoint_every: int = 10
    resume: bool = True
    proxy: ProxySettings = field(default_factory=ProxySettings)
    ppo: PPOSettings = field(default_factory=PPOSettings)
    video_size: int = 256
    device: str = "cpu"
    torch_threads: int | None = 1

    def __post_init__(self):
        if self.camera is None:
            self.camera = get_task(self.task).reward_camera
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ValueError(f"torch_threads={self.torch_threads}: expected at least 1, or None")
        if self.reward not in PROXY_REWARDS:
            raise ValueError(f"reward={self.reward!r}: expected one of {PROXY_REWARDS}")
        if self.reward_precision not in PRECISIONS:
            raise ValueError(f"reward_precision={self.reward_precision!r}: expected one of {PRECISIONS}")
        if self.out_of_bounds not in OUT_OF_BOUNDS:
            raise ValueError(f"out_of_bounds={self.out_of_bounds!r}: expected one of {OUT_OF_BOUNDS}")
        if not self.reach_shaping >= 0:
            raise ValueError(f"reach_shaping={self.reach_shaping}: expected >= 0 (0 = off)")
        if not self.effort_cost >= 0:
            raise ValueError(f"effort_cost={self.effort_cost}: expected >= 0 (0 = off)")
        if self.total_steps <= 0 or self.eval_episodes <= 0:
            raise ValueError(
                f"total_steps={self.total_steps}, eval_episodes={self.eval_episodes}: expected > 0"
            )
        if not self.learning_factor >= 1:
            raise ValueError(f"learning_factor={self.learning_factor}: expected >= 1 (1 = off)")
        if self.checkpoint_every < 1:
            raise ValueError(f"checkpoint_every={self.checkpoint_every}: expected >= 1 PPO iterations")
        if self.check_every < 0:
            raise ValueError(f"check_every={self.check_every}: expected >= 0 PPO iterations (0 = never)")
        if not self.max_minutes > 0:
            raise ValueError(f"max_minutes={self.max_minutes}: expected a positive budget")
        if not 0 < self.confirm_success_rate <= 1:
            raise ValueError(f"confirm_success_rate={self.confirm_success_rate}: expected in (0, 1]")
        if self.reward != "oracle":  # last: it may load (and announce) the shipped encoder
            self.encoder.path = encoder_or_default(self.encoder.path, "--encoder.path")

    def _encoder_fingerprint(self) -> str:
        try:
            return encoder_fingerprint(self.encoder.path)
        except Exception as err:  # the same one line as a failed load, before anything is written
            raise not_an_encoder(self.encoder.path, err) from err

    def run_identity(self) -> dict:
        """What a resumed run must share with the checkpoint it continues (budgets, evaluation and outputs
        may change; the task, the reward and the learner may not)."""
        goal = None if self.goal_image is None else file_sha256(self.goal_image)
        keep = ("task", "camera", "seed", "reward", "alpha", "out_of_bounds", "reach_shaping", "effort_cost")
        return {
            **{k: getattr(self, k) for k in keep},
            "encoder": None if self.reward == "oracle" else self._encoder_fingerprint(),
            "goal_image_sha256": goal,
            "proxy": json.loads(json.dumps(asdict(self.proxy), default=str)),
            "ppo": json.loads(json.dumps(asdict(self.ppo), default=str)),
        }
