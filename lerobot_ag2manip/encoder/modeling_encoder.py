"""The agent-agnostic encoder: a ResNet trunk with a linear head, saved and loaded Hugging Face style
(a directory with ``config.json`` and ``model.safetensors``, local path or Hub id)."""

from __future__ import annotations

import dataclasses
import json
import logging
import re
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from torch import nn

from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.fileio import file_sha256, write_file

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
PROVENANCE_NAME = "provenance.json"
# The shipped default (tools/ship_default_encoder.py builds it; provenance.json says from what and how).
DEFAULT_ENCODER_DIR = Path(__file__).parent / "default"
DEFAULT_ENCODER = "default"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class AgentAgnosticEncoder(nn.Module):
    """F: image -> R^K. ``forward`` takes float images in [0, 1]; ``embed`` takes uint8 frames."""

    def __init__(self, config: EncoderConfig | None = None):
        super().__init__()
        self.config = config or EncoderConfig()
        trunk = getattr(torchvision.models, self.config.architecture)(weights=None)
        features = trunk.fc.in_features
        trunk.fc = nn.Identity()
        self.trunk = trunk
        self.head = nn.Linear(features, self.config.embedding_dim)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images: (B, 3, S, S) float in [0, 1], S = config.image_size -> (B, K)."""
        return self.head(self.trunk((images - self.mean) / self.std))

    def preprocess(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        """uint8 frames (B, H, W, 3) or (B, 3, H, W) -> (B, 3, S, S) float in [0, 1] on the model's device."""
        x = torch.as_tensor(frames)
        if x.ndim != 4 or x.dtype != torch.uint8 or 3 not in (x.shape[1], x.shape[-1]):
            raise ValueError(f"frames have shape {tuple(x.shape)} {x.dtype}: expected (B, H, W, 3) uint8")
        if x.shape[-1] == 3 and x.shape[1] != 3:
            x = x.permute(0, 3, 1, 2)
        x = x.to(self.mean.device).float().div_(255.0)
        size = self.config.image_size
        if x.shape[-2:] != (size, size):
            if self.config.pin_size:
                raise ValueError(
                    f"frames are {x.shape[-2]}x{x.shape[-1]} px: this encoder is pinned to {size}x{size}"
                )
            x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        return x

    @torch.no_grad()
    def embed(self, frames: np.ndarray | torch.Tensor, batch_size: int = 64) -> torch.Tensor:
        """uint8 frames (N, H, W, 3) -> (N, K) float32 embeddings on the CPU, in eval mode, no gradient."""
        was_training = self.training
        self.eval()
        try:
            out = [
                self(self.preprocess(frames[i : i + batch_size])).float().cpu()
                for i in range(0, len(frames), batch_size)
            ]
        finally:
            self.train(was_training)
        z = torch.cat(out) if out else torch.empty(0, self.config.embedding_dim)
        bad = torch.nonzero(~torch.isfinite(z).all(dim=1)).flatten()
        if len(bad):  # a NaN here would turn into NaN rewards, progress and weights downstream
            raise ValueError(
                f"the encoder gave a non-finite embedding for {len(bad)} of {len(z)} frames (first: frame "
                f"{int(bad[0])}): its weights or these frames hold NaN or inf"
            )
        return z

    # -- weights --------------------------------------------------------------------------------------------

    def load_trunk_weights(self, path: str | Path) -> None:
        """Start the trunk from a local torchvision / timm ResNet checkpoint (a state dict file); its
        classifier (``fc.*``) is dropped. Nothing is downloaded."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"trunk checkpoint {path} does not exist")
        state = _read_state_dict(path)
        if isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
        cleaned = {}
        for key, value in state.items():
            for prefix in ("module.", "model.", "trunk."):
                key = key.removeprefix(prefix)
            if not key.startswith("fc."):
                cleaned[key] = value
        missing, unexpected = self.trunk.load_state_dict(cleaned, strict=False)
        if missing or unexpected:
            raise ValueError(
                f"trunk checkpoint {path} does not fit a {self.config.architecture}: "
                f"missing {missing[:5]}, unexpected {unexpected[:5]}"
            )

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (atomically per file)."""
        from safetensors.torch import save_file

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        write_file(directory / WEIGHTS_NAME, lambda p: save_file(state, str(p)))
        write_file(
            directory / CONFIG_NAME, lambda p: Path(p).write_text(json.dumps(self.config.to_dict(), indent=2))
        )
        return directory

    @classmethod
    def from_pretrained(cls, path_or_repo_id: str | Path, device: str | torch.device = "cpu"):
        """Load from a local directory, ``default`` (the shipped encoder), or from the Hub by repo id (when
        it is not a local path); see ``encoder_directory``."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        directory = encoder_directory(path_or_repo_id)
        config_file, weights_file = directory / CONFIG_NAME, directory / WEIGHTS_NAME
        for file in (config_file, weights_file):
            if not file.is_file():
                raise FileNotFoundError(f"encoder {path_or_repo_id}: no {file.name} in {directory}")
        try:
            raw = json.loads(config_file.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"encoder {path_or_repo_id}: {config_file} is not valid JSON ({err})") from err
        model = cls(EncoderConfig.from_dict(raw, source=str(config_file)))
        try:
            state = load_file(str(weights_file))
        except (SafetensorError, OSError) as err:
            raise ValueError(f"encoder {path_or_repo_id}: {weights_file} is corrupt ({err})") from err
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as err:
            first = str(err).splitlines()[0]
            raise ValueError(
                f"encoder {path_or_repo_id}: weights do not match its config.json ({first})"
            ) from err
        return model.to(device).eval()


def random_encoder(config: EncoderConfig | None = None, seed: int = 0) -> AgentAgnosticEncoder:
    """A randomly initialised network: the floor every learned encoder must beat."""
    generator_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        return AgentAgnosticEncoder(config).eval()
    finally:
        torch.random.set_rng_state(generator_state)


def default_encoder_dir() -> Path:
    """The shipped default encoder's folder, after checking its files against ``provenance.json`` (a clone
    without its large files, or a truncated download, is named instead of failing later)."""
    provenance_file = DEFAULT_ENCODER_DIR / PROVENANCE_NAME
    if not provenance_file.is_file():
        raise FileNotFoundError(f"the default encoder is missing: no {provenance_file}")
    for name, expected in json.loads(provenance_file.read_text())["sha256"].items():
        file = DEFAULT_ENCODER_DIR / name
        if not file.is_file() or file_sha256(file) != expected:
            raise ValueError(
                f"the default encoder's {file} is missing or altered (its SHA-256 is not the one in "
                f"{provenance_file}); reinstall the package or rebuild it with tools/ship_default_encoder.py"
            )
    return DEFAULT_ENCODER_DIR


def encoder_or_default(path_or_repo_id: str | Path | None, flag: str) -> str:
    """``path_or_repo_id``, or ``default`` (the shipped encoder) when it is unset, which is logged with the
    encoder's name and weights hash so that a run says what it used."""
    if path_or_repo_id:
        return str(path_or_repo_id)
    provenance = json.loads((default_encoder_dir() / PROVENANCE_NAME).read_text())
    logging.getLogger(__name__).warning(
        "no %s given: using the shipped default encoder %s (%s, weights SHA-256 %s...)",
        flag,
        DEFAULT_ENCODER_DIR,
        provenance["name"],
        provenance["sha256"][WEIGHTS_NAME][:12],
    )
    return DEFAULT_ENCODER


def encoder_directory(path_or_repo_id: str | Path) -> Path:
    """The local folder of an encoder: ``default`` -> the shipped one (checked); a folder as it is; a path
    that looks local (absolute, starting with ``.`` or ``~``, several ``/``, or under an existing folder) ->
    an error naming it; else a Hub repo id, downloaded (config and weights only; cached by huggingface_hub).
    """
    if str(path_or_repo_id) == DEFAULT_ENCODER:
        return default_encoder_dir()
    directory = Path(path_or_repo_id).expanduser()
    if directory.is_dir():
        return directory
    text = str(path_or_repo_id)
    if _looks_local(text):
        kind = "is a file, not a directory" if directory.exists() else "does not exist"
        repo_like = text.count("/") == 1 and not text.startswith(("/", ".", "~")) and not directory.exists()
        hub = (
            " (a Hub id whose namespace is also a folder here: run from another folder)" if repo_like else ""
        )
        raise FileNotFoundError(
            f"encoder {path_or_repo_id}: the local path {directory} {kind} (expected a directory with "
            f"{CONFIG_NAME} and {WEIGHTS_NAME}){hub}"
        )
    return _download(text)


def encoder_fingerprint(path_or_repo_id: str | Path) -> str:
    """What names an encoder whatever folder it is loaded from: ``random[:SEED]`` as written, else
    ``sha256:`` and its weights' hash, so that a run moved to another checkout or virtual environment (where
    the shipped encoder's folder is another) still resumes; an ``@PX`` input size stays in the name."""
    text, image_size = _split_input_size(str(path_or_repo_id))
    size = "" if image_size is None else f"@{image_size}"
    if _random_seed(text) is not None:
        return text + size
    return "sha256:" + file_sha256(encoder_directory(text) / WEIGHTS_NAME) + size


def _looks_local(text: str) -> bool:
    """A Hub repo id is ``name`` or ``namespace/name``; anything else, or ``namespace`` existing here, is a
    path the user meant on this machine."""
    if text.startswith(("/", ".", "~")) or "\\" in text or text.count("/") > 1 or text.endswith("/"):
        return True
    return Path(text).exists() or ("/" in text and Path(text.split("/")[0]).is_dir())


def load_encoder(spec: str | Path, device: str = "cpu") -> AgentAgnosticEncoder:
    """``random`` / ``random:SEED``: the untrained floor (128 px); ``default``: the shipped encoder; else a
    path or Hub id for ``from_pretrained``. Any of them ``@PX`` (``default@128``, ``random:0@64``): frames
    resized to PX instead of the size in its config (a ResNet takes any size; what it learned may not)."""
    text, image_size = _split_input_size(str(spec))
    seed = _random_seed(text)
    encoder = random_encoder(seed=seed) if seed is not None else AgentAgnosticEncoder.from_pretrained(text)
    if image_size is not None:
        encoder.config = dataclasses.replace(encoder.config, image_size=image_size)
    return encoder.to(device)


def parse_encoders(spec: str) -> dict[str, str]:
    """``name=SPEC[,...]`` (a bare ``random`` names itself) as {name: spec} for ``load_encoder``."""
    out = {}
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        name, _, path = item.partition("=")
        out[name] = path or name
    if not out:
        raise ValueError("encoders is empty: pass --encoders=name=DIR[,name=DIR...][,random]")
    return out


def _split_input_size(text: str) -> tuple[str, int | None]:
    """``(spec, PX)`` of ``spec@PX``; ``(text, None)`` without the suffix."""
    match = re.fullmatch(r"(.+)@(\d+)", text)
    return (match[1], int(match[2])) if match else (text, None)


def _random_seed(text: str) -> int | None:
    """The seed of a ``random[:SEED]`` spec, None for any other spec."""
    if text != "random" and not text.startswith("random:"):
        return None
    match = re.fullmatch(r"random(?::(\d+))?", text)
    if match is None:
        raise ValueError(f"encoder {text!r}: expected random or random:SEED, optionally @PX")
    return int(match[1] or 0)


def _read_state_dict(path: Path) -> dict:
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"trunk checkpoint {path} cannot be read as a state dict ({err})") from err


def _download(repo_id: str) -> Path:
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import HFValidationError

    try:
        return Path(snapshot_download(repo_id, allow_patterns=[CONFIG_NAME, WEIGHTS_NAME]))
    except HFValidationError as err:
        raise FileNotFoundError(f"encoder {repo_id}: not a local directory nor a valid Hub repo id") from err
    except Exception as err:  # offline, unknown repo, ...: the Hub's own reason, on one line
        reason = " ".join(str(err).split()) or type(err).__name__
        raise FileNotFoundError(
            f"encoder {repo_id}: not a local directory, and the Hub cannot provide it: {reason}"
        ) from err
