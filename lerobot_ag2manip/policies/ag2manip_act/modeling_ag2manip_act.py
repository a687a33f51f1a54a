"""ACT whose ``forward`` can return one loss per sample, the contract of ``lerobot-train``'s sample
weighting. The network and the mean loss are ACT's own."""

from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.utils.constants import ACTION, OBS_IMAGES
from torch import Tensor

from lerobot_ag2manip.policies.ag2manip_act.configuration_ag2manip_act import Ag2ManipACTConfig


class Ag2ManipACTPolicy(ACTPolicy):
    config_class = Ag2ManipACTConfig
    name = "ag2manip_act"

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """``mean``: ACT's loss. ``none``: (B,) per sample: the masked L1 of its chunk plus kl_weight times
        its KL term (their batch mean is ACT's loss when every sample has the same number of valid steps)."""
        if reduction == "mean":
            return super().forward(batch)
        if reduction != "none":
            raise ValueError(f"reduction={reduction!r}: expected 'mean' or 'none'")
        if self.config.image_features:
            batch = dict(batch)  # a shallow copy: the caller's batch is left as it was
            batch[OBS_IMAGES] = [batch[key] for key in self.config.image_features]
        actions_hat, (mu, log_sigma_x2) = self.model(batch)
        valid = ~batch["action_is_pad"].unsqueeze(-1)  # (B, chunk, 1)
        abs_err = (batch[ACTION] - actions_hat).abs() * valid  # (B, chunk, action_dim)
        per_sample = abs_err.sum((1, 2)) / (valid.sum((1, 2)) * abs_err.shape[-1]).clamp_min(1)
        info = {"l1_loss": per_sample.mean().item()}
        if self.config.use_vae and log_sigma_x2 is not None:
            kld = (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1)  # (B,)
            info["kld_loss"] = kld.mean().item()
            per_sample = per_sample + self.config.kl_weight * kld
        return per_sample, info
