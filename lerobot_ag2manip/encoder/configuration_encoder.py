"""Configuration of the agent-agnostic visual encoder F: image -> R^K (paper Sec. III-A)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

ARCHITECTURES = ("resnet18", "resnet34", "resnet50")
SIMILARITIES = ("l2", "cosine")
CONFIG_TYPE = "ag2manip_encoder"


@dataclass
class EncoderConfig:
    """The encoder: a torchvision ResNet trunk (its fc replaced) and a linear head to ``embedding_dim``.

    The default is CPU-friendly (ResNet-18 at 128 px); ``EncoderConfig.paper()`` is the paper's model
    (ResNet-50, K = 1024, 256 px; the authors' code resizes to 256x256).

    Attributes:
        architecture: trunk, one of ``ARCHITECTURES``.
        embedding_dim: K, the size of the embedding.
        image_size: frames are resized to ``image_size`` x ``image_size`` before the trunk.
        pin_size: refuse frames of another size instead of resizing them (when the user pinned the size).
        similarity: S(z, z') used by the objectives, the reward and progress: ``l2`` (negative L2 distance,
            the paper's) or ``cosine``.
    """

    architecture: str = "resnet18"
    embedding_dim: int = 1024
    image_size: int = 128
    pin_size: bool = False
    similarity: str = "l2"

    def __post_init__(self):
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"architecture={self.architecture!r}: expected one of {ARCHITECTURES}")
        if not isinstance(self.embedding_dim, int) or self.embedding_dim < 1:
            raise ValueError(f"embedding_dim={self.embedding_dim!r}: expected a positive integer")
        if not isinstance(self.image_size, int) or not 32 <= self.image_size <= 1024:
            raise ValueError(f"image_size={self.image_size!r}: expected an integer between 32 and 1024 px")
        if self.similarity not in SIMILARITIES:
            raise ValueError(f"similarity={self.similarity!r}: expected one of {SIMILARITIES}")

    @classmethod
    def paper(cls) -> EncoderConfig:
        return cls(architecture="resnet50", embedding_dim=1024, image_size=256)

    def to_dict(self) -> dict:
        return {"type": CONFIG_TYPE, **asdict(self)}

    @classmethod
    def from_dict(cls, raw: dict, source: str = "config") -> EncoderConfig:
        raw = dict(raw)
        kind = raw.pop("type", CONFIG_TYPE)
        if kind != CONFIG_TYPE:
            raise ValueError(f"{source}: type {kind!r} is not an {CONFIG_TYPE} config")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ValueError(f"{source}: unknown encoder config fields {unknown}; expected {sorted(known)}")
        return cls(**raw)
