"""Pre/post-processing of ``ag2manip_awr``: LeRobot's default steps, and a clamp of the unnormalised actions
to the Franka FR3's joint limits and gripper range (the policy drives a real arm)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, ProcessorStepRegistry
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from lerobot.processor.pipeline import PolicyActionProcessorStep

from lerobot_ag2manip.policies.ag2manip_awr.configuration_ag2manip_awr import Ag2ManipAWRConfig


def fr3_action_limits() -> tuple[list[float], list[float]]:
    """(low, high) of the FR3 action (fr3_joint1..7 in rad, gripper opening width in m), from its model."""
    from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, fr3_model, robot_index

    robot = robot_index(fr3_model())
    return [*robot.arm_lower.tolist(), 0.0], [*robot.arm_upper.tolist(), GRIPPER_MAX_WIDTH]


@dataclass
@ProcessorStepRegistry.register(name="ag2manip_clamp_action")
class ClampActionProcessorStep(PolicyActionProcessorStep):
    """Clamps each action dimension to [low, high]. NaN stays NaN, for the robot or env to refuse."""

    low: list[float] = field(default_factory=list)
    high: list[float] = field(default_factory=list)

    def __post_init__(self):
        if len(self.low) != len(self.high) or any(
            lo > hi for lo, hi in zip(self.low, self.high, strict=True)
        ):
            raise ValueError(
                f"clamp limits low={self.low} high={self.high}: expected equal lengths, low <= high"
            )

    def action(self, action: PolicyAction) -> PolicyAction:
        if action.shape[-1] != len(self.low):
            raise ValueError(f"action has {action.shape[-1]} dimensions: the clamp expects {len(self.low)}")
        low = torch.tensor(self.low, dtype=action.dtype, device=action.device)
        high = torch.tensor(self.high, dtype=action.dtype, device=action.device)
        return torch.minimum(torch.maximum(action, low), high)

    def get_config(self) -> dict[str, Any]:
        return {"low": list(self.low), "high": list(self.high)}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def make_ag2manip_awr_pre_post_processors(
    config: Ag2ManipAWRConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> Batch -> Device -> Normalize; Unnormalize -> [Clamp to the FR3's limits] -> Device(cpu)."""
    s = make_default_policy_processor_steps(config, dataset_stats)
    output_steps = [s.unnormalize, s.to_cpu]
    if config.action_limits == "fr3":
        low, high = fr3_action_limits()
        output_steps.insert(1, ClampActionProcessorStep(low=low, high=high))
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, s.to_device, s.normalize],
        output_steps=output_steps,
    )
