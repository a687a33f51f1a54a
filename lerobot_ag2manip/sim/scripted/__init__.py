"""Scripted agents: the shared stage plan (``plan``), the FR3's expert (``fr3``) and the human hand's script
(``hand``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from lerobot_ag2manip.sim.scripted.fr3 import ScriptedExpert
from lerobot_ag2manip.sim.scripted.hand import HandScript
from lerobot_ag2manip.sim.scripted.plan import PlanFollower

if TYPE_CHECKING:
    from lerobot_ag2manip.sim.env import Ag2ManipEnv


def scripted_agent(
    env: Ag2ManipEnv, suboptimal: str | Sequence[str] | None = None, seed: int = 0
) -> PlanFollower:
    """The scripted driver of the env's embodiment: the FR3 expert, or the human hand's script."""
    if env.embodiment.name == "hand":
        return HandScript(env, suboptimal, seed)
    return ScriptedExpert(env, suboptimal, seed)
