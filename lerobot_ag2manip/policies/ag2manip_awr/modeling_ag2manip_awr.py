"""``ag2manip_awr``: an action-chunk regressor whose training samples are weighted by how much they move the
scene toward the goal in the agent-agnostic embedding (advantage-weighted regression, paper Sec. IV-D).

Network: each camera image -> shared backbone -> Linear(image_feature_dim) -> LayerNorm; concatenated with
the normalised state -> MLP -> chunk_size x action_dim normalised actions, by default as offsets from the
current state (``relative_actions``).
"""

from __future__ import annotations

import logging
from collections import deque
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from lerobot_ag2manip.datasets.frames import check_dataset_root
from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import IMAGENET_MEAN, IMAGENET_STD, AgentAgnosticEncoder
from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig
from lerobot_ag2manip.progress.weights import (
    DROPPED_WEIGHT,
    advantage_table,
    awr_weights,
    dropped_share,
    effective_sample_size,
)

logger = logging.getLogger(__name__)


def trunk_map(trunk: nn.Module, x: Tensor, layer: int) -> Tensor:
    """A torchvision ResNet's feature map after stage ``layer`` (1-4): (B, 3, S, S) -> (B, C, h, w) with
    h = w = S / 2^(layer + 1) for layer >= 2 (S / 4 after stage 1)."""
    x = trunk.maxpool(trunk.relu(trunk.bn1(trunk.conv1(x))))
    for stage in range(1, layer + 1):
        x = getattr(trunk, f"layer{stage}")(x)
    return x


class ResNetFeatures(nn.Module):
    """What a ResNet trunk gives the policy, flattened: (B, 3, S, S) in [0, 1] -> (B, out_dim), either the
    global-pooled vector (the trunk's output, or the encoder's embedding when there is a ``head``) or, with
    ``spatial_layer``, the feature map after that stage (``out_shape`` = (C, h, w)) for a spatial pooling.
    Subclasses provide ``trunk`` and ``head`` and call ``_setup``."""

    trunk: nn.Module
    head: nn.Module | None

    def _setup(self, image_size: int, spatial_layer: int | None) -> None:
        self.image_size = image_size
        self.spatial_layer = spatial_layer
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        modes = {module: module.training for module in self.modules()}
        self.eval()  # the probe must not touch batch-norm statistics
        with torch.no_grad():
            self.out_shape = tuple(self.features(torch.zeros(1, 3, image_size, image_size)).shape[1:])
        for module, training in modes.items():
            module.train(training)
        self.out_dim = int(np.prod(self.out_shape))

    def features(self, images: Tensor) -> Tensor:
        x = (images - self.mean) / self.std
        if self.spatial_layer is not None:
            return trunk_map(self.trunk, x, self.spatial_layer)
        x = self.trunk(x)
        return x if self.head is None else self.head(x)

    def forward(self, images: Tensor) -> Tensor:
        return self.features(images).flatten(1)


class ResNet18Backbone(ResNetFeatures):
    """torchvision ResNet-18 from scratch at ``image_size``."""

    def __init__(self, image_size: int, spatial_layer: int | None = None):
        super().__init__()
        self.trunk = torchvision.models.resnet18(weights=None)
        self.trunk.fc = nn.Identity()
        self.head = None
        self._setup(image_size, spatial_layer)


class EncoderBackbone(ResNetFeatures):
    """The agent-agnostic encoder (its trunk and head: the K-dimensional embedding; or the trunk's map) at
    its own input size or ``image_size``."""

    def __init__(
        self, encoder: AgentAgnosticEncoder, image_size: int | None = None, spatial_layer: int | None = None
    ):
        super().__init__()
        config = encoder.config
        if image_size is not None and config.pin_size and image_size != config.image_size:
            raise ValueError(
                f"encoder_image_size={image_size}: the encoder is pinned to {config.image_size} px"
            )
        self.encoder = encoder  # the checkpoint's keys stay backbone.encoder.*
        self._setup(image_size or config.image_size, spatial_layer)

    @property
    def trunk(self) -> nn.Module:
        return self.encoder.trunk

    @property
    def head(self) -> nn.Module:
        return self.encoder.head


class SpatialSoftmax(nn.Module):
    """Keypoints of a feature map: a 1x1 convolution to ``keypoints`` channels, a softmax over each channel's
    positions, and its expected (x, y) in [-1, 1] (Levine et al.; LeRobot's Diffusion Policy pools so).
    (B, C*h*w) -> (B, 2 * keypoints)."""

    def __init__(self, shape: tuple[int, int, int], keypoints: int):
        super().__init__()
        channels, height, width = shape
        self.shape = shape
        self.conv = nn.Conv2d(channels, keypoints, 1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        grid = torch.stack([xs.flatten(), ys.flatten()], 1)  # (h*w, 2)
        self.register_buffer("grid", grid, persistent=False)
        self.out_dim = 2 * keypoints

    def forward(self, features: Tensor) -> Tensor:
        maps = self.conv(features.view(-1, *self.shape)).flatten(2)  # (B, keypoints, h*w)
        return (maps.softmax(-1) @ self.grid).flatten(1)  # (B, keypoints * 2)


class FlattenMap(nn.Module):
    """A feature map reduced to ``channels`` by a 1x1 convolution and flattened, every position kept:
    (B, C*h*w) -> (B, channels*h*w)."""

    def __init__(self, shape: tuple[int, int, int], channels: int):
        super().__init__()
        self.shape = shape
        self.conv = nn.Conv2d(shape[0], channels, 1)
        self.out_dim = channels * shape[1] * shape[2]

    def forward(self, features: Tensor) -> Tensor:
        return F.relu(self.conv(features.view(-1, *self.shape))).flatten(1)


def build_pooling(config: Ag2ManipAWRConfig, backbone: ResNetFeatures) -> nn.Module:
    """How each camera's backbone features become a vector (``image_pooling``)."""
    if config.image_pooling == "global":
        pool = nn.Identity()
        pool.out_dim = backbone.out_dim
        return pool
    if config.image_pooling == "spatial_softmax":
        return SpatialSoftmax(backbone.out_shape, config.spatial_keypoints)
    return FlattenMap(backbone.out_shape, config.spatial_keypoints)


def build_backbone(config: Ag2ManipAWRConfig) -> ResNetFeatures:
    layer = None if config.image_pooling == "global" else config.spatial_layer
    if config.vision_backbone == "resnet18":
        return ResNet18Backbone(config.image_size, layer)
    if config.encoder_config is not None:  # a checkpoint: the weights come with the policy's
        encoder = AgentAgnosticEncoder(EncoderConfig.from_dict(config.encoder_config))
        return EncoderBackbone(encoder, config.encoder_image_size, layer)
    path = config.backbone_path or config.encoder_path
    encoder = load_saved_encoder(path, "backbone_path" if config.backbone_path else "encoder_path")
    config.encoder_config = encoder.config.to_dict()
    return EncoderBackbone(encoder, config.encoder_image_size, layer)


def load_saved_encoder(path: str, flag: str) -> AgentAgnosticEncoder:
    try:
        return AgentAgnosticEncoder.from_pretrained(path)
    except (OSError, ValueError) as error:
        raise ValueError(f"policy.{flag}={path!r} does not load as an encoder: {error}") from None


class Ag2ManipAWRPolicy(PreTrainedPolicy):
    """Progress-weighted action-chunk regression (see ``Ag2ManipAWRConfig``)."""

    config_class = Ag2ManipAWRConfig
    name = "ag2manip_awr"

    def __init__(self, config: Ag2ManipAWRConfig, dataset_meta=None, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.image_keys = list(config.image_features)
        self.backbone = build_backbone(config)
        if config.freeze_backbone:
            self.backbone.requires_grad_(False)
        self.pool = build_pooling(config, self.backbone)
        # Embedding norms differ by encoder; the LayerNorm puts every backbone's features on one scale.
        self.image_proj = nn.Sequential(
            nn.Linear(self.pool.out_dim, config.image_feature_dim), nn.LayerNorm(config.image_feature_dim)
        )
        state_dim = config.robot_state_feature.shape[0]
        self.action_dim = config.action_feature.shape[0]
        # The state -> action map in normalised units, for relative actions: a = state + offset. Saved with
        # the weights (the policy sees only normalised tensors; these undo the two normalisations).
        for name in ("state_mean", "state_std", "action_mean", "action_std"):
            self.register_buffer(
                name, torch.zeros(self.action_dim) if "mean" in name else torch.ones(self.action_dim)
            )
        # 1 where the action is an offset from the state, 0 where it is absolute. Set when training starts
        # and saved with the weights, so that a checkpoint from before the split loads as all-relative.
        self.register_buffer("relative_mask", torch.ones(self.action_dim))
        if config.relative_actions and dataset_stats is not None:
            for prefix, key in (("state", OBS_STATE), ("action", ACTION)):
                getattr(self, f"{prefix}_mean").copy_(torch.as_tensor(dataset_stats[key]["mean"]).float())
                getattr(self, f"{prefix}_std").copy_(torch.as_tensor(dataset_stats[key]["std"]).float())
            self.relative_mask[config.absolute_action_dims] = 0.0
        object_dim = config.env_state_feature.shape[0] if config.use_object_state else 0
        layers, width = [], len(self.image_keys) * config.image_feature_dim + state_dim + object_dim
        for _ in range(config.n_layers):
            layers += [nn.Linear(width, config.hidden_dim), nn.GELU(), nn.Dropout(config.dropout)]
            width = config.hidden_dim
        layers.append(nn.Linear(width, config.chunk_size * self.action_dim))
        self.head = nn.Sequential(*layers)
        # Built for training only, never saved with the weights: per-sample weights and, with a frozen
        # backbone, every dataset frame's backbone features (camera key -> (frames, out_dim)), both by
        # global frame index.
        self.sample_weights: Tensor | None = None
        self.feature_cache: dict[str, Tensor] = {}
        if dataset_meta is not None:
            self.check_dataset(dataset_meta)
            if config.weighting == "awr":
                self.sample_weights = self.build_sample_weights(dataset_meta)
            if config.freeze_backbone and config.cache_features and not config.random_shift:
                self.feature_cache = self.build_feature_cache(Path(dataset_meta.root))
        self.reset()

    # -- set-up -----------------------------------------------------------------------------------------

    def check_dataset(self, dataset_meta) -> None:
        """Fail at start-up, not mid-training: image sizes the backbone cannot take, short episodes."""
        pinned = getattr(getattr(self.backbone, "encoder", None), "config", None)
        for key in self.image_keys:
            shape = tuple(dataset_meta.features[key]["shape"])  # (H, W, 3)
            if pinned is not None and pinned.pin_size and shape[:2] != (pinned.image_size,) * 2:
                raise ValueError(
                    f"{key} is {shape[1]}x{shape[0]} px but the encoder is pinned to "
                    f"{pinned.image_size}x{pinned.image_size}: record at that size or use an unpinned encoder"
                )
        columns = [OBS_STATE, ACTION, *([OBS_ENV_STATE] if self.config.use_object_state else [])]
        require_finite_columns(Path(dataset_meta.root), columns)
        lengths = np.asarray(dataset_meta.episodes["length"])
        short = np.flatnonzero(lengths < self.config.horizon)
        if self.config.weighting == "awr" and len(short):
            raise ValueError(
                f"episodes {short.tolist()} have fewer frames ({lengths[short].tolist()}) than the advantage "
                f"horizon k = {self.config.horizon}"
            )

    def build_sample_weights(self, dataset_meta) -> Tensor:
        from lerobot_ag2manip.progress.annotation import cached_progress

        config = self.config
        root = Path(config.progress_root or dataset_meta.root)
        if config.progress_root is not None:
            check_same_episodes(Path(dataset_meta.root), root)
        camera = config.progress_key
        table, path = cached_progress(
            root, config.encoder_path, camera, config.goal_image, config.progress_cache_dir
        )
        table = advantage_table(
            table, config.horizon, config.advantage_normalization, config.advantage_progress
        )
        weights = awr_weights(
            table["advantage"].to_numpy(),
            config.awr_temperature,
            config.awr_max_weight,
            config.awr_mask_regressing,
        )
        total = dataset_meta.total_frames
        index = table["index"].to_numpy()
        if index.min() < 0 or index.max() >= total:
            raise ValueError(f"progress table {path} indexes frames beyond the dataset's {total}")
        lookup = torch.full((total,), float("nan"))
        lookup[torch.as_tensor(index)] = torch.as_tensor(weights)
        require_every_frame(~torch.isnan(lookup), dataset_meta, f"AWR weight (progress table {path})")
        # How much data the weighting leaves; a large tau trades it for selectivity.
        ess = effective_sample_size(weights)
        logger.info(
            "AWR weights from %s: median %.3f, min %.3f, max %.3f, %.1f %% clipped at w_max, %.1f %% under "
            "%g (all but dropped), effective sample size %.0f %%",
            path,
            np.median(weights),
            weights.min(),
            weights.max(),
            100 * np.mean(weights >= config.awr_max_weight),
            100 * dropped_share(weights),
            DROPPED_WEIGHT,
            100 * ess,
        )
        return lookup

    @torch.no_grad()
    def build_feature_cache(self, root: Path) -> dict[str, Tensor]:
        """The frozen backbone on every frame of the dataset, once: training steps then cost the head only.
        Frames are read as the data loader reads them and go through the same resize and backbone as in
        ``image_features``."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        dataset = LeRobotDataset(f"local/{root.name}", root=root)
        self.backbone.eval()  # frozen: the statistics it runs with in training (see ``train``)
        return dataset_backbone_features(self.backbone, dataset, self.image_keys)

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def train(self, mode: bool = True):
        super().train(mode)
        if self.config.freeze_backbone:
            self.backbone.eval()  # frozen means frozen batch-norm statistics too
        return self

    def reset(self):
        self._action_queue: deque[Tensor] = deque([], maxlen=self.config.n_action_steps)
        # Temporal ensembling: the last chunk_size chunks, newest first (chunk j was predicted j steps ago).
        self._chunks: deque[Tensor] = deque([], maxlen=self.config.chunk_size)

    # -- network ----------------------------------------------------------------------------------------

    def predict_normalized_chunk(self, batch: dict[str, Tensor]) -> Tensor:
        """batch: images (B, 3, H, W) in [0, 1], state (B, S) [and object state (B, E)] normalised
        -> (B, chunk_size, action_dim)."""
        features = [self.image_proj(self.pool(self.image_features(batch, key))) for key in self.image_keys]
        state = last_step(batch[OBS_STATE])
        if self.training and self.config.state_noise:  # normalised units: each dimension's std
            state = state + self.config.state_noise * torch.randn_like(state)
        if self.config.use_object_state:
            features.append(last_step(batch[OBS_ENV_STATE]))
        out = self.head(torch.cat([*features, state], dim=-1))  # (B, chunk_size * action_dim)
        out = out.view(-1, self.config.chunk_size, self.action_dim)
        if self.config.relative_actions:  # the current state, in normalised action units, plus the offsets
            current = (state * self.state_std + self.state_mean - self.action_mean) / self.action_std
            out = out + (current * self.relative_mask).unsqueeze(1)
        return out

    def image_features(self, batch: dict[str, Tensor], key: str) -> Tensor:
        """(B, out_dim) backbone features of camera ``key``: from the feature cache while training (the
        batch's ``index`` says which frames), else computed."""
        if self.training and key in self.feature_cache and "index" in batch:
            return self.feature_cache[key][batch["index"].long().cpu()].to(batch[key].device)
        images = batch[key]
        if images.ndim == 5:  # (B, n_obs_steps = 1, 3, H, W)
            images = images[:, -1]
        if self.training and self.config.random_shift:
            images = random_shift(images, self.config.random_shift)
        return self.backbone_features(images)

    def backbone_features(self, images: Tensor) -> Tensor:
        """images (B, 3, H, W) in [0, 1] -> (B, out_dim), resized to the backbone's input size."""
        return frame_features(self.backbone, images)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        return self.predict_normalized_chunk(batch)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One action (B, action_dim) per call; a new chunk is predicted when the queue runs out, or at every
        call with ``temporal_ensemble_coeff``."""
        self.eval()
        coeff = self.config.temporal_ensemble_coeff
        if coeff is not None:
            self._chunks.appendleft(self.predict_normalized_chunk(batch))
            planned = torch.stack([chunk[:, j] for j, chunk in enumerate(self._chunks)])  # (n, B, action_dim)
            age = torch.arange(len(planned) - 1, -1, -1, device=planned.device)  # 0: the oldest chunk
            weights = torch.exp(-coeff * age.float())
            return (weights[:, None, None] * planned).sum(0) / weights.sum()
        if not self._action_queue:
            chunk = self.predict_normalized_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))  # n_action_steps x (B, action_dim)
        return self._action_queue.popleft()

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """L1 regression of the action chunk, masked where the chunk runs past the episode's end.

        ``reduction="mean"``: the AWR-weighted mean, sum(w_i l_i) / sum(w_i) (uniform weights for plain BC
        or when the batch carries no ``index``). ``reduction="none"``: the unweighted per-sample losses
        (B,), so that an external weighting (``lerobot-train --sample_weighting``) replaces the AWR weights
        rather than compounding them."""
        if reduction not in ("mean", "none"):
            raise ValueError(f"reduction={reduction!r}: expected 'mean' or 'none'")
        predicted = self.predict_normalized_chunk(batch)
        error = F.l1_loss(predicted, batch[ACTION], reduction="none")  # (B, chunk_size, action_dim)
        valid = (
            ~batch["action_is_pad"]
            if "action_is_pad" in batch
            else torch.ones_like(error[..., 0], dtype=bool)
        )
        per_sample = (error * valid.unsqueeze(-1)).sum((1, 2)) / (valid.sum(1) * self.action_dim).clamp_min(1)
        if reduction == "none":
            return per_sample, {"l1_loss": per_sample.mean().item()}
        weights = self.batch_weights(batch, per_sample)
        loss = (weights * per_sample).sum() / weights.sum().clamp_min(1e-8)  # a masked batch: 0
        return loss, {"l1_loss": per_sample.mean().item(), "awr_weight_mean": weights.mean().item()}

    def batch_weights(self, batch: dict[str, Tensor], per_sample: Tensor) -> Tensor:
        if self.sample_weights is None or "index" not in batch:
            return torch.ones_like(per_sample)
        index = batch["index"].long().cpu()
        return self.sample_weights[index].to(per_sample.device, per_sample.dtype)


def last_step(x: Tensor) -> Tensor:
    """(B, n_obs_steps, D) or (B, D) -> (B, D)."""
    return x[:, -1] if x.ndim == 3 else x


def random_shift(images: Tensor, pad: int) -> Tensor:
    """images (B, C, H, W) -> the same size, each moved by its own random (dx, dy) in [-pad, pad] with the
    edge pixels repeated into the gap."""
    b, c, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    dy, dx = torch.randint(0, 2 * pad + 1, (2, b, 1), device=images.device)
    rows = (torch.arange(h, device=images.device) + dy)[:, None, :, None]  # (B, 1, H, 1)
    cols = (torch.arange(w, device=images.device) + dx)[:, None, None, :]  # (B, 1, 1, W)
    batch = torch.arange(b, device=images.device)[:, None, None, None]
    channel = torch.arange(c, device=images.device)[None, :, None, None]
    return padded[batch, channel, rows, cols]


def frame_features(backbone: nn.Module, images: Tensor) -> Tensor:
    """images (B, 3, H, W) in [0, 1] -> (B, out_dim), resized to the backbone's input size."""
    size = backbone.image_size
    if images.shape[-2:] != (size, size):
        images = F.interpolate(images, size=(size, size), mode="bilinear", antialias=True)
    return backbone(images.to(next(backbone.parameters()).device))


def dataset_backbone_features(backbone: nn.Module, dataset, keys: list[str]) -> dict[str, Tensor]:
    """Camera key -> (frames, out_dim) backbone features of every frame of a LeRobotDataset, by global frame
    index; frames are read as the data loader reads them (``decode_episode``)."""
    from lerobot_ag2manip.datasets.frames import decode_episode

    meta = dataset.meta
    cache = {}
    for key in keys:
        features = torch.zeros(meta.total_frames, backbone.out_dim)
        filled = torch.zeros(meta.total_frames, dtype=torch.bool)
        for episode in range(meta.total_episodes):
            start = int(meta.episodes[episode]["dataset_from_index"])
            frames = torch.from_numpy(decode_episode(dataset, episode, key)).permute(0, 3, 1, 2)
            for i in range(0, len(frames), 256):
                images = frames[i : i + 256].float().div_(255.0)
                features[start + i : start + i + len(images)] = frame_features(backbone, images)
            filled[start : start + len(frames)] = True
        require_every_frame(filled & torch.isfinite(features).all(1), meta, f"{key} feature")
        cache[key] = features
    return cache


def require_finite_columns(root: Path, columns: list[str]) -> None:
    """Refuse a dataset with a NaN or inf state or action (it would make every loss NaN), naming the frame."""
    import pandas as pd

    for file in sorted(root.glob("data/**/*.parquet")):
        table = pd.read_parquet(file, columns=[*columns, "episode_index", "frame_index"])
        for column in columns:
            values = np.stack(table[column].to_numpy())  # (frames, dim)
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if bad.size:
                row = table.iloc[bad[0]]
                raise ValueError(
                    f"dataset {root}: {column} of episode {row.episode_index} frame {row.frame_index} = "
                    f"{values[bad[0]].tolist()} ({bad.size} such in {file.name}): expected finite values"
                )


def require_every_frame(present: Tensor, dataset_meta, what: str) -> None:
    """Refuse a per-frame table with a hole (or a non-finite value): naming the first missing frame beats
    training on a made-up weight of 1 or features of 0 for it."""
    missing = torch.nonzero(~present).flatten()
    if len(missing) == 0:
        return
    first = int(missing[0])
    starts = np.asarray(dataset_meta.episodes["dataset_from_index"])
    episode = int(np.searchsorted(starts, first, side="right") - 1)
    raise ValueError(
        f"no finite {what} for episode {episode} frame {first - int(starts[episode])} (global index {first}; "
        f"{len(missing)} of {len(present)} frames): the table does not cover the dataset it trains on"
    )


def check_same_episodes(dataset_root: Path, progress_root: Path) -> None:
    """The progress dataset must index the same frames as the training dataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    check_dataset_root(progress_root, "policy.progress_root")
    ours = LeRobotDatasetMetadata(f"local/{dataset_root.name}", root=dataset_root).episodes["length"]
    theirs = LeRobotDatasetMetadata(f"local/{progress_root.name}", root=progress_root).episodes["length"]
    if list(ours) != list(theirs):
        raise ValueError(
            f"policy.progress_root={progress_root} does not have the training dataset's episodes "
            f"(episode lengths {list(theirs)[:5]}... vs {list(ours)[:5]}...)"
        )
