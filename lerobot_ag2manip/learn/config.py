"""Flags of ``ag2manip-learn``: goal image -> proxy skill -> FR3 dataset -> ag2manip_awr -> lerobot-eval."""

from __future__ import annotations

import json
import shlex
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import (
    ABSOLUTE_ACTION_DIMS,
    LR_SCHEDULES,
    Ag2ManipAWRConfig,
)
from lerobot_ag2manip.progress.weights import ADVANTAGE_PROGRESS
from lerobot_ag2manip.proxy.config import EncoderSettings, PPOSettings, TrainProxyConfig
from lerobot_ag2manip.proxy.env import ProxySettings
from lerobot_ag2manip.proxy.reward import PRECISIONS, PROXY_REWARDS
from lerobot_ag2manip.retarget.planner import RetargetSettings
from lerobot_ag2manip.sim.tasks import TaskSpec, get_task

STAGES = ("goal", "proxy", "retarget", "mask", "train", "eval")


@dataclass
class ProxyStageSettings:
    """Stage 2, the proxy skill (``ag2manip-train-proxy``'s code). Defaults are ``TrainProxyConfig``'s, but
    for the budget (``max_minutes``, ``total_steps``, ``learning_factor``), which the learn command sets
    for its tasks.

    Attributes:
        reward: ``shaped`` (the paper's Eq. 4), ``similarity``, ``authors`` or ``oracle`` (a state-based
            diagnostic: the skill is then not learned from the goal image).
        out_of_bounds: how a frame with a moving body out of the workspace or the camera's view is scored:
            ``worst`` (-1) or ``image``; see ``TrainProxyConfig``.
        reach_shaping: c of the reach's potential-based reward term (0: off); see ``TrainProxyConfig``.
        effort_cost: c of the interaction's effort term (0: off); see ``TrainProxyConfig``.
        max_minutes: wall-clock budget of PPO, a backstop for a slow or busy machine: ``total_steps`` is
            the budget (the same on every machine), and training stops earlier once the deterministic
            evaluation confirms the skill (``confirm_success_rate``).
        total_steps: env steps of PPO at most: 54,000 covers the four tasks' confirmed stops (18,000 to
            43,200 steps; MoveBasket evaluated 100 % at 49,200), about 4 minutes on an AVX-512 BF16 CPU and
            14 on an AVX2 one (BENCHMARKS.md, "The stop rule").
        learning_factor: the step budget of a run still learning at ``total_steps`` (a training episode
            succeeded in its last iterations, the evaluation did not confirm yet), as a multiple of
            ``total_steps``; 1 stops every run there. The built-in tasks' runs stopped by 50,400 steps, so
            it changes none of them; the novel PullTray's were still learning at 54,000 (training 69-81 %,
            evaluation 10-40 %).
        reward_precision: the encoder's during PPO: ``fp32`` (default: the same course of PPO on every CPU
            kind measured), ``bf16`` (about 1.3x the loop's rate where the CPU has it natively) or ``auto``
            (bf16 where native); see ``TrainProxyConfig``.
        stop_success_rate: see ``max_minutes``.
        confirm_success_rate: see ``max_minutes``; below it PPO goes on.
        check_every: PPO iterations between deterministic evaluations once a training episode succeeded,
            whatever the training success (0 = only at ``stop_success_rate``).
        eval_episodes: deterministic evaluation episodes; none succeeding stops the run here, after
            ``restarts``.
        restarts: how many times PPO starts over, from a fresh network and PPO seed (``--seed`` + 1000 k for
            the k-th restart), when none of a run's evaluation episodes succeeded; the failed runs are kept
            in ``proxy_tries/``. PPO's course is a matter of its seed: PushBlock's proxy fails at seed 1,
            its training episodes no longer reaching the block after iteration 13, and learns at seeds 0 and
            2. A proxy that succeeds on its first run is the same with any value (it is not in the stage's
            key); a larger value given to a failed run continues with the next restart.
        agent: the proxy agent and its episode (``--proxy.agent.episode_steps``, ...).
        ppo: PPO hyper-parameters (``--proxy.ppo.n_envs``, ...).
    """

    reward: str = TrainProxyConfig.reward
    out_of_bounds: str = TrainProxyConfig.out_of_bounds
    reach_shaping: float = TrainProxyConfig.reach_shaping
    effort_cost: float = TrainProxyConfig.effort_cost
    max_minutes: float = 20.0
    total_steps: int = 54_000
    learning_factor: float = 2.0
    reward_precision: str = TrainProxyConfig.reward_precision
    stop_success_rate: float = TrainProxyConfig.stop_success_rate
    confirm_success_rate: float = TrainProxyConfig.confirm_success_rate
    check_every: int = TrainProxyConfig.check_every
    eval_episodes: int = TrainProxyConfig.eval_episodes
    restarts: int = 1
    agent: ProxySettings = field(default_factory=ProxySettings)
    ppo: PPOSettings = field(default_factory=PPOSettings)

    def __post_init__(self):
        if self.reward not in PROXY_REWARDS:
            raise ValueError(f"proxy.reward={self.reward!r}: expected one of {PROXY_REWARDS}")
        if self.reward_precision not in PRECISIONS:
            raise ValueError(
                f"proxy.reward_precision={self.reward_precision!r}: expected one of {PRECISIONS}"
            )
        if self.max_minutes <= 0 or self.total_steps <= 0 or self.eval_episodes <= 0:
            raise ValueError(
                f"proxy.max_minutes={self.max_minutes}, proxy.total_steps={self.total_steps}, "
                f"proxy.eval_episodes={self.eval_episodes}: expected > 0"
            )
        if self.check_every < 0:
            raise ValueError(
                f"proxy.check_every={self.check_every}: expected >= 0 PPO iterations (0 = never)"
            )
        if not self.learning_factor >= 1:
            raise ValueError(f"proxy.learning_factor={self.learning_factor}: expected >= 1 (1 = off)")
        if self.restarts < 0:
            raise ValueError(f"proxy.restarts={self.restarts}: expected >= 0 (0 = one run only)")

    def train_proxy_fields(self) -> dict:
        """These settings as ``TrainProxyConfig`` fields (of the same names; ``agent`` is its ``proxy``)."""
        own = ("agent", "restarts")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in own} | {
            "proxy": self.agent
        }


@dataclass
class PolicyStageSettings:
    """Stage 5, ``ag2manip_awr`` trained by LeRobot's ``lerobot-train`` (a normal LeRobot checkpoint).
    Defaults are ``Ag2ManipAWRConfig``'s, but for ``weighting``, ``learning_rate``, ``lr_schedule``,
    ``n_action_steps`` and ``state_noise``, which the learn command sets for few successful demonstrations
    (BENCHMARKS.md).

    Attributes:
        steps: optimisation steps.
        batch_size: samples per step.
        weighting: ``uniform`` (plain behaviour cloning, the default since 2026-12-24) or ``awr`` (weights
            from the encoder's progress toward the goal image, ``ag2manip_awr``'s own default). The learn
            command keeps only retargeted episodes that succeeded, and on those the progress dips where the
            arm hides the object in the agent-agnostic frames: the weights left half of the grasp frames
            under 0.1, and PushBlock's policy missed its grasps (40.0 % against 74.7 % uniform, 3 seeds;
            PickBag 100 % either way; BENCHMARKS, "PushBlock: what the progress weights erase").
        awr_temperature: tau of the advantage weights.
        advantage_progress: the progress the advantage is taken on (``ag2manip_awr``'s
            ``advantage_progress``): ``raw`` (as measured) or ``running_max`` (each episode's best so far).
        learning_rate: AdamW's learning rate (the Table III runs used 1e-3).
        lr_schedule: ``cosine`` (``learning_rate`` annealed to 0 over ``steps``: the policy's last weights
            are those of a small step, not a noisy one) or ``constant``. Cosine gave 88.7-96.0 % on the
            four tasks with a spread of at most 8.6 points over 3 seeds, where constant gave 74.0-97.3 % and
            up to 25.9 (BENCHMARKS, "The learning-rate schedule").
        chunk_size: actions predicted per call (also the advantage horizon).
        n_action_steps: actions executed per predicted chunk: all 10 of the chunk by default (the policy
            config's 5 re-plans halfway). Executing the whole chunk gave 95.3-98.0 % on the four tasks at 3
            seeds, PushDrawer +9.3 and MoveBasket +5.3 points over 5 of 10 (BENCHMARKS, "Executing the whole
            chunk").
        state_noise: noise on the arm state the policy reads while training, in units of each state
            dimension's std (``ag2manip_awr``'s ``state_noise``; 0 is off): the policy learns to bring back an
            arm that is off its demonstrations, at its start or on its way. 0.2 gained on every task
            measured, most where small errors decide (BENCHMARKS, "The arm's start, and
            ``--policy.state_noise``").
        absolute_action_dims: the action dimensions predicted as values, not as offsets from the state: the
            gripper's (``ag2manip_awr``'s default; ``[]`` is every dimension relative, as before
            2026-12-24). A width command relative to the measured width slipped open during a pull and
            ran on to 0 on a missed grasp; absolute, it gained on every novel task (BENCHMARKS, "The
            gripper's command").
        save_freq: steps between checkpoints (a killed run resumes from the last one).
        num_workers: data-loader processes.
        seed: lerobot-train's seed.
        extra_args: more ``lerobot-train`` flags, space-separated (e.g. ``--policy.hidden_dim=256``).
    """

    steps: int = 3000
    batch_size: int = 32
    weighting: str = "uniform"
    awr_temperature: float = Ag2ManipAWRConfig.awr_temperature
    advantage_progress: str = Ag2ManipAWRConfig.advantage_progress
    learning_rate: float = 1e-3
    lr_schedule: str = "cosine"
    chunk_size: int = Ag2ManipAWRConfig.chunk_size
    n_action_steps: int = 10
    state_noise: float = 0.2
    absolute_action_dims: list[int] = field(default_factory=lambda: list(ABSOLUTE_ACTION_DIMS))
    save_freq: int = 1000
    num_workers: int = 2
    seed: int = 1000
    extra_args: str = ""

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 1 or self.save_freq < 1:
            raise ValueError(
                f"policy.steps={self.steps}, policy.batch_size={self.batch_size}, "
                f"policy.save_freq={self.save_freq}: expected >= 1"
            )
        if self.weighting not in ("awr", "uniform"):
            raise ValueError(f"policy.weighting={self.weighting!r}: expected 'awr' or 'uniform'")
        if self.advantage_progress not in ADVANTAGE_PROGRESS:
            raise ValueError(
                f"policy.advantage_progress={self.advantage_progress!r}: expected one of {ADVANTAGE_PROGRESS}"
            )
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"policy.lr_schedule={self.lr_schedule!r}: expected one of {list(LR_SCHEDULES)}")
        if not 0 <= self.state_noise <= 1:
            raise ValueError(f"policy.state_noise={self.state_noise}: expected 0 (off) to 1 state std")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"policy.n_action_steps={self.n_action_steps}: "
                f"expected 1 to policy.chunk_size={self.chunk_size}"
            )


@dataclass
class EvalStageSettings:
    """Stage 6, ``lerobot-eval --env.type=ag2manip`` on seeds no earlier stage used.

    Attributes:
        episodes: evaluation episodes.
        batch_size: envs stepped together (LeRobot's ``--eval.batch_size``).
        seed: the first episode's reset seed (episode ``i`` uses ``seed + i``); proxy training uses seeds
            from 0, its evaluation from 100,000 and the retargeting rollouts from 200,000.
        episode_length: control steps per episode (None: the task's own ``episode_steps``); a shorter one
            gives a quick look at a policy, a longer one more time to a slow one.
    """

    episodes: int = 20
    batch_size: int = 10
    seed: int = 300_000
    episode_length: int | None = None

    def __post_init__(self):
        if self.episodes < 1 or self.batch_size < 1:
            raise ValueError(
                f"eval.episodes={self.episodes}, eval.batch_size={self.batch_size}: expected >= 1"
            )
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"eval.episode_length={self.episode_length}: expected a positive step count")


@dataclass
class LearnConfig:
    """Flags of ``ag2manip-learn``.

    Attributes:
        task: a built-in task (PushDrawer, CloseCabinet, PickBag, MoveBasket).
        task_file: a task YAML of your own (its MJCF beside it); its task replaces ``task``.
        goal_image: the goal image (RGB, any size: centre-cropped and resized with a warning). Default: the
            task's rendered agent-free goal image (the solved state from the ``seed`` scene).
        camera: the camera the reward and the policy see (one of the task's cameras); default: the task's
            ``reward_camera`` (``left`` for the built-in tasks: the one camera from which the proxy learned
            all four in the Table I analog).
        policy_cameras: the cameras recorded into the FR3 dataset and seen by the policy, comma-separated
            (unset: ``camera`` alone). ``camera`` must be among them: its agent-agnostic frames give the
            progress toward the goal image that weights the policy's samples; the others are seen only.
        image_size: side of the policy's camera images (px) in the dataset and in evaluation.
        encoder: ``--encoder.path``, a saved encoder (``ag2manip-pretrain``'s ``encoder/``) or a Hub id;
            unset or ``default``: the shipped one (``lerobot_ag2manip/encoder/default``, see its
            ``provenance.json``).
        output_dir: every stage's output, ``summary.json`` and ``report.html``.
        seed: seed of the proxy's PPO and of the retargeting rollouts.
        episodes: FR3 episodes wanted in the retargeted dataset. 40 since 2026-12-24: with the gripper's
            command absolute, the four built-in tasks scored 96-100 % at 3 seeds with 40, and the four
            novel tasks of ``examples/tasks`` 58.7 % over the four, where 20 gave 48.3 (BENCHMARKS, "The
            gripper's command"); retargeting takes about a minute more.
        max_attempts: proxy rollouts tried at most to get them (default 3 x ``episodes``).
        min_episodes: the gate before the policy: fewer retargeted episodes than this stop the loop with the
            command that continues it (default: half of ``episodes``, rounded up; 1 trains on whatever
            was retargeted).
        device: where the encoder, the policy's training and its evaluation run (``cpu``, ``cuda``).
        stop_after: the last stage to run (one of ``STAGES``): ``mask`` gives the retargeted dataset and its
            agent-agnostic copy without a policy, e.g. to train policies of one's own on it.
        proxy: stage 2 (``--proxy.max_minutes``, ...).
        retarget: stage 3 (``--retarget.follow_speed``, ...).
        policy: stage 5 (``--policy.steps``, ...).
        eval: stage 6 (``--eval.episodes``, ...).
    """

    task: str = "PushDrawer"
    task_file: Path | None = None
    goal_image: Path | None = None
    camera: str | None = None
    policy_cameras: str | None = None
    image_size: int = 96
    encoder: EncoderSettings = field(default_factory=EncoderSettings)
    output_dir: Path = Path("outputs/learn")
    seed: int = 0
    episodes: int = 40
    max_attempts: int | None = None
    min_episodes: int | None = None
    device: str = "cpu"
    stop_after: str = "eval"
    proxy: ProxyStageSettings = field(default_factory=ProxyStageSettings)
    retarget: RetargetSettings = field(default_factory=RetargetSettings)
    policy: PolicyStageSettings = field(default_factory=PolicyStageSettings)
    eval: EvalStageSettings = field(default_factory=EvalStageSettings)

    def __post_init__(self):
        if self.camera is None:
            self.camera = _reward_camera(self.task, self.task_file)
        if not 32 <= self.image_size <= 512:
            raise ValueError(f"image_size={self.image_size}: expected 32 to 512 px")
        if self.episodes < 1:
            raise ValueError(f"episodes={self.episodes}: expected at least 1")
        if self.max_attempts is None:
            self.max_attempts = 3 * self.episodes
        if self.stop_after not in STAGES:
            raise ValueError(f"stop_after={self.stop_after!r}: expected one of {STAGES}")
        if self.max_attempts < self.episodes:
            raise ValueError(f"max_attempts={self.max_attempts}: expected at least episodes={self.episodes}")
        if self.policy_cameras is not None and self.camera not in (*self.policy_camera_names, None):
            raise ValueError(
                f"policy_cameras={self.policy_cameras!r}: expected the reward camera {self.camera!r} among "
                "them (its frames give the progress that weights the policy's samples)"
            )
        if self.min_episodes is None:
            self.min_episodes = -(-self.episodes // 2)
        if not 1 <= self.min_episodes <= self.episodes:
            raise ValueError(f"min_episodes={self.min_episodes}: expected 1 to episodes={self.episodes}")

    @property
    def policy_camera_names(self) -> tuple[str, ...]:
        """The cameras the dataset records and the policy sees: ``camera`` first, then the others."""
        names = [c.strip() for c in (self.policy_cameras or self.camera).split(",") if c.strip()]
        return tuple(dict.fromkeys([self.camera, *names] if self.camera in names else names))


def _reward_camera(task: str, task_file: Path | None) -> str | None:
    """The task's ``reward_camera``, or None for a task that does not load: ``LearnRun`` refuses it then, in
    the words of its checks, before any stage."""
    try:
        return (get_task(task) if task_file is None else TaskSpec.from_file(task_file)).reward_camera
    except Exception:
        return None


def learn_command(cfg: LearnConfig, **overrides) -> str:
    """The ``ag2manip-learn`` command line of ``cfg`` (its flags that differ from the defaults) with
    ``overrides`` on top, named as their flags with ``__`` for the dots (``proxy__max_minutes=10``): what a
    stopped run prints to continue it."""
    flags = _flags(asdict(cfg))
    defaults = _flags(asdict(LearnConfig()))
    # The budgets that follow --episodes by default stay unsaid when they still do.
    derived = LearnConfig(episodes=cfg.episodes)
    defaults |= {"max_attempts": derived.max_attempts, "min_episodes": derived.min_episodes}
    if cfg.task_file is not None:
        flags.pop("task")
    flags |= {name.replace("__", "."): value for name, value in overrides.items()}
    words = [f"--{name}={_flag_value(value)}" for name, value in flags.items() if value != defaults.get(name)]
    return shlex.join(["ag2manip-learn", *words])


def _flags(config: dict, prefix: str = "") -> dict:
    flat = {}
    for name, value in config.items():
        if isinstance(value, dict):
            flat |= _flags(value, f"{prefix}{name}.")
        else:
            flat[prefix + name] = value
    return flat


def _flag_value(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list | tuple):
        return json.dumps(list(value))
    return "null" if value is None else str(value)
