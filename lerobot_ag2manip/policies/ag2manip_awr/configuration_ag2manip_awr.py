"""Configuration of ``ag2manip_awr``: action-chunk regression weighted by agent-agnostic progress."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig

from lerobot_ag2manip.encoder.modeling_encoder import encoder_or_default
from lerobot_ag2manip.progress.weights import ADVANTAGE_PROGRESS

BACKBONES = ("encoder", "resnet18")
POOLINGS = ("global", "spatial_softmax", "flatten")
WEIGHTINGS = ("awr", "uniform")
NORMALIZATIONS = ("episode", "dataset")
ACTION_LIMITS = ("fr3", "none")
LR_SCHEDULES = ("constant", "cosine")
ABSOLUTE_ACTION_DIMS = (-1,)  # the gripper, last in the FR3's actions and in LeRobot's arms'


@PreTrainedConfig.register_subclass("ag2manip_awr")
@dataclass
class Ag2ManipAWRConfig(PreTrainedConfig):
    """Few-shot imitation with advantage-weighted regression on agent-agnostic progress (paper Sec. IV-D).

    Each training sample (an observation and the next ``chunk_size`` actions) is weighted by
    w_t = min(exp(awr_temperature * (p_{t+k} - p_t)), awr_max_weight), with k = ``advantage_horizon``
    (default ``chunk_size``) and p the progress toward the goal in the frozen encoder's embedding (see
    ``lerobot_ag2manip.progress.annotation``); the loss is normalised by the batch's weights.
    The progress table is computed once per dataset and encoder and cached.

    Inputs: every image feature of the dataset (a shared backbone per camera) and ``observation.state``;
    ``observation.environment_state`` (the simulator's object state, recorded as ground truth) is dropped
    from the inputs, since the real arm has no such sensor, unless ``use_object_state`` asks for it.
    Output: a chunk of ``chunk_size`` actions, of which ``n_action_steps`` are executed from a queue.

    Attributes:
        n_obs_steps: observation steps per sample (1: the current frame).
        chunk_size: actions predicted per call; also the advantage horizon k.
        n_action_steps: actions executed from each predicted chunk before the policy is queried again.
        temporal_ensemble_coeff: m of ACT's temporal ensembling (unset: off). With it the policy predicts a
            chunk at every step and executes the weighted mean of what each of the last ``chunk_size``
            chunks planned for that step, weights exp(-m i) with i = 0 for the oldest (ACT uses 0.01).
            Needs ``n_action_steps=1``; an evaluation-time setting (training is the same).
        normalization_mapping: per feature type; images are left in [0, 1] (the backbones normalise them).
        vision_backbone: ``encoder`` (the agent-agnostic encoder's trunk and head, from ``backbone_path``
            or else ``encoder_path``) or ``resnet18`` (a torchvision ResNet-18 trained from scratch).
        backbone_path: a saved encoder for the ``encoder`` backbone, when it should differ from the one
            that gives the weights.
        freeze_backbone: keep the backbone's weights (and batch-norm statistics) fixed.
        cache_features: with a frozen backbone, compute every training frame's features once at start-up
            (memory: frames x cameras x feature size x 4 bytes) instead of at every step.
        image_size: input size of the ``resnet18`` backbone (of the ``encoder``: ``encoder_image_size``).
        encoder_image_size: input size of the ``encoder`` backbone (default: the size it was trained at; a
            larger one gives a larger feature map to the spatial poolings).
        image_pooling: how a camera's backbone output becomes a vector: ``global`` (the backbone's pooled
            vector: the encoder's embedding, or ResNet-18's 512 numbers), ``spatial_softmax`` (keypoints of
            the feature map after stage ``spatial_layer``: a 1x1 convolution to ``spatial_keypoints``
            channels and each channel's expected (x, y), as LeRobot's Diffusion Policy pools) or ``flatten``
            (that map reduced to ``spatial_keypoints`` channels, every position kept).
        spatial_layer: the ResNet stage (1-4) whose feature map the spatial poolings read (stage 3 of a
            64 px input is 4 x 4, stage 4 is 2 x 2).
        spatial_keypoints: keypoints of ``spatial_softmax``, channels of ``flatten``.
        random_shift: shift each training image by up to this many pixels (edge-padded, then a random crop
            back to its size, per sample: DrQ's augmentation); 0 is off. With a frozen backbone the features
            are then computed at every step rather than cached.
        image_feature_dim: each camera's features are projected to this size.
        relative_actions: predict the chunk as offsets from the current state (the action and the state
            must be the same quantities, as the FR3's joint targets and joint positions are); ``False``
            predicts absolute actions.
        absolute_action_dims: with ``relative_actions``, the action dimensions still predicted as absolute
            values (negative indices count from the end). The default, ``[-1]``, is the gripper of the FR3
            and of LeRobot's arms, whose gripper comes last: a gripper's width is a command to close, not a
            position to track. As an offset from the measured width, a held object that slips opens the
            command further, and fingers that close on nothing run on to 0. ``[]`` keeps every dimension
            relative (the behaviour before 2026-12-24). A checkpoint keeps the split it was trained with.
        state_noise: while training, add Gaussian noise of this std (in units of each state dimension's
            dataset std) to the state the head reads, with the recorded actions as targets: the policy sees
            the arm off its demonstrated path and learns the way back (with relative actions, an offset
            that undoes the noise, which a small dataset's regression otherwise shrinks toward its mean).
            0 is off.
        use_object_state: also read ``observation.environment_state`` (the objects' true joints and poses)
            next to the images: the ceiling that perfect perception would give on the same demonstrations.
            Simulation only (``lerobot-eval`` of the ag2manip env passes that state), never a real arm.
        hidden_dim, n_layers: the MLP from [image features, state] to the action chunk.
        dropout: in the MLP.
        weighting: ``awr`` (progress-weighted) or ``uniform`` (plain behaviour cloning, the baseline).
        encoder_path: the saved encoder (an ``ag2manip-pretrain`` ``encoder`` folder) whose embeddings give
            the progress; needed for ``awr`` and for the ``encoder`` backbone.
        progress_camera: the image feature the progress is computed on (default: the first image feature).
        goal_image: a task goal image (PNG/JPG at the camera's size) instead of each episode's last frame.
        progress_root: a dataset with the same episodes whose frames the progress is computed on, e.g.
            the agent-agnostic copy written by ``ag2manip-mask`` (default: the training dataset).
        progress_cache_dir: where progress tables are cached (default ``$AG2MANIP_CACHE/progress`` or
            ``~/.cache/lerobot_ag2manip/progress``).
        awr_temperature: tau, the inverse temperature of the advantage weights.
        awr_max_weight: w_max, the clip on the weights.
        advantage_horizon: k, the frames between the two observations compared to the goal (default
            ``chunk_size``: the span of the predicted chunk; the paper compares the next observation, 1).
        advantage_normalization: ``episode`` divides each episode's similarity gain by its own start
            distance to the goal (progress 0 at the first frame, 1 at the goal); ``dataset`` divides by the
            mean start distance of all episodes, so an episode that starts near the goal is not magnified.
        advantage_progress: the progress the advantage is taken on: ``raw`` (as measured) or
            ``running_max`` (each episode's best progress so far). A dip in the measured progress, where the
            arm hides the object in the agent-agnostic frames, gives the frames entering it a negative
            advantage (weights near 0 at tau = 30: those frames are all but dropped) and the frames leaving it
            a positive one; on the running maximum both are 0 and only new progress is weighted up.
        awr_mask_regressing: weight 0 for samples whose advantage is negative (the hard mask of LeRobot's
            RA-BC), instead of exp(tau A) > 0.
        action_limits: ``fr3`` clamps the postprocessed actions to the Franka FR3's joint limits and
            gripper width (the policy drives a real arm); ``none`` leaves them as predicted.
        encoder_config: the backbone encoder's architecture, filled in when the policy is first built, so
            that a checkpoint loads without the encoder folder.
        optimizer_lr, optimizer_weight_decay: AdamW.
        lr_schedule: ``constant`` (``optimizer_lr`` throughout) or ``cosine`` (annealed from
            ``optimizer_lr`` to 0 over the run's ``--steps``, LeRobot's ``cosine_annealing_with_warmup``
            without warmup): the last weights are then those of a small step size, not a noisy one.
    """

    n_obs_steps: int = 1
    chunk_size: int = 10
    n_action_steps: int = 5
    temporal_ensemble_coeff: float | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    vision_backbone: str = "encoder"
    backbone_path: str | None = None
    freeze_backbone: bool = True
    cache_features: bool = True
    image_size: int = 96
    encoder_image_size: int | None = None
    image_pooling: str = "global"
    spatial_layer: int = 3
    spatial_keypoints: int = 32
    random_shift: int = 0
    image_feature_dim: int = 256
    relative_actions: bool = True
    absolute_action_dims: list[int] = field(default_factory=lambda: list(ABSOLUTE_ACTION_DIMS))
    state_noise: float = 0.0
    use_object_state: bool = False
    hidden_dim: int = 512
    n_layers: int = 3
    dropout: float = 0.1

    weighting: str = "awr"
    encoder_path: str | None = None
    progress_camera: str | None = None
    goal_image: str | None = None
    progress_root: str | None = None
    progress_cache_dir: str | None = None
    awr_temperature: float = 30.0
    awr_max_weight: float = 20.0
    advantage_horizon: int | None = None
    advantage_normalization: str = "episode"
    advantage_progress: str = "raw"
    awr_mask_regressing: bool = False

    action_limits: str = "fr3"
    encoder_config: dict | None = None

    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 1e-4
    lr_schedule: str = "constant"

    def __post_init__(self):
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise ValueError(f"n_obs_steps={self.n_obs_steps}: only the current observation (1) is supported")
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size={self.chunk_size}: expected at least 1")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"n_action_steps={self.n_action_steps}: expected between 1 and chunk_size={self.chunk_size}"
            )
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(
                f"temporal_ensemble_coeff={self.temporal_ensemble_coeff} needs n_action_steps=1 (a chunk "
                f"every step), got n_action_steps={self.n_action_steps}"
            )
        choices = {
            "vision_backbone": BACKBONES,
            "image_pooling": POOLINGS,
            "weighting": WEIGHTINGS,
            "advantage_normalization": NORMALIZATIONS,
            "advantage_progress": ADVANTAGE_PROGRESS,
            "action_limits": ACTION_LIMITS,
            "lr_schedule": LR_SCHEDULES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r}: expected one of {allowed}")
        needs_encoder = self.weighting == "awr" or (
            self.vision_backbone == "encoder" and self.backbone_path is None
        )
        # A loaded checkpoint carries encoder_config and its weights, and needs no encoder folder.
        if needs_encoder and self.encoder_path is None and self.encoder_config is None:
            self.encoder_path = encoder_or_default(None, "--policy.encoder_path")
        if self.awr_temperature < 0 or self.awr_max_weight <= 0:
            raise ValueError(
                f"awr_temperature={self.awr_temperature}, awr_max_weight={self.awr_max_weight}: expected "
                "tau >= 0 and w_max > 0"
            )
        if self.advantage_horizon is not None and self.advantage_horizon < 1:
            raise ValueError(f"advantage_horizon={self.advantage_horizon}: expected at least 1 frame")
        for name in ("image_size", "encoder_image_size"):
            size = getattr(self, name)
            if size is not None and not 32 <= size <= 1024:
                raise ValueError(f"{name}={size}: expected 32 to 1024 px")
        if not 1 <= self.spatial_layer <= 4:
            raise ValueError(f"spatial_layer={self.spatial_layer}: expected a ResNet stage, 1 to 4")
        if not 0 <= self.state_noise <= 1:
            raise ValueError(f"state_noise={self.state_noise}: expected 0 (off) to 1 state std")
        if not 0 <= self.random_shift <= 16:
            raise ValueError(f"random_shift={self.random_shift}: expected 0 (off) to 16 px")
        if self.spatial_keypoints < 1:
            raise ValueError(f"spatial_keypoints={self.spatial_keypoints}: expected at least 1")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> CosineAnnealingWithWarmupSchedulerConfig | None:
        if self.lr_schedule == "cosine":
            return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=0)
        return None

    def validate_features(self) -> None:
        if not self.use_object_state:
            self.input_features = {
                k: f for k, f in self.input_features.items() if f.type is not FeatureType.ENV
            }
        elif self.env_state_feature is None:
            raise ValueError(
                "use_object_state=true needs observation.environment_state among the input features: record "
                "the dataset with the object state (ag2manip-record / ag2manip-retarget do by default)"
            )
        if not self.image_features:
            raise ValueError("ag2manip_awr needs at least one image feature (observation.images.<camera>)")
        if self.robot_state_feature is None:
            raise ValueError("ag2manip_awr needs observation.state among the input features")
        if self.progress_camera is not None and self.progress_key not in self.image_features:
            raise ValueError(
                f"progress_camera={self.progress_camera!r}: the dataset has no image feature "
                f"{self.progress_key!r}; it has {list(self.image_features)}"
            )
        if self.action_feature is None:
            raise ValueError("ag2manip_awr needs an 'action' output feature")
        if self.relative_actions and self.action_feature.shape != self.robot_state_feature.shape:
            raise ValueError(
                f"relative_actions needs actions shaped like observation.state ({self.action_feature.shape} "
                f"vs {self.robot_state_feature.shape}); pass --policy.relative_actions=false"
            )
        action_dim = self.action_feature.shape[0]
        if any(not -action_dim <= d < action_dim for d in self.absolute_action_dims):
            raise ValueError(
                f"absolute_action_dims={self.absolute_action_dims}: the action has {action_dim} dimensions "
                f"(indices {-action_dim} to {action_dim - 1})"
            )
        if self.action_limits == "fr3" and self.action_feature.shape != (8,):
            raise ValueError(
                f"action_limits='fr3' expects 8 actions (fr3_joint1..7.pos, gripper.pos), the dataset has "
                f"{self.action_feature.shape}; pass --policy.action_limits=none for another robot"
            )

    @property
    def horizon(self) -> int:
        """k of the advantage p_{t+k} - p_t."""
        return self.chunk_size if self.advantage_horizon is None else self.advantage_horizon

    @property
    def progress_key(self) -> str:
        if self.progress_camera is None:
            return next(iter(self.image_features))
        if self.progress_camera.startswith("observation.images."):
            return self.progress_camera
        return f"observation.images.{self.progress_camera}"

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
