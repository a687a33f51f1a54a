"""``ag2manip-record``: record scripted episodes of one task (or all) as LeRobotDatasets.

ag2manip-record --task=PushDrawer --episodes=20 --output_dir=data/push_drawer
ag2manip-record --task=all --episodes=3 --output_dir=outputs/record      # one dataset per task + table
ag2manip-record --task=all --embodiment=hand --agent_hidden=true --output_dir=data/hand   # "human" videos
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from lerobot_ag2manip.datasets.recorder import record
from lerobot_ag2manip.scripts import console_script, parse_flags
from lerobot_ag2manip.sim.tasks import task_names


@dataclass
class RecordConfig:
    """Flags of ``ag2manip-record``.

    Attributes:
        task: a task name, or ``all`` for every task (each in ``output_dir/<Task>``).
        embodiment: ``fr3`` (the scripted Franka expert) or ``hand`` (the floating human hand: a stand-in for
            human videos; state and action are the hand's pose and grip).
        episodes: episodes to record (in total, when resuming).
        output_dir: dataset root; must not exist or be empty unless ``resume``.
        cameras: comma-separated cameras recorded as ``observation.images.<camera>``.
        image_height, image_width: image size in pixels.
        fps: control and recording rate.
        suboptimal: comma-separated plan degradations (``sim/scripted/plan.py``): detour, pause, failed_grasp,
            noise (these still succeed; ``all`` is all four), stop_short, let_go, undo (these fail;
            ``failing`` is all three). Which episode succeeded is in ``summary.json``.
        suboptimal_fraction: fraction of episodes (chosen by seed) that get the degradations.
        suboptimal_choice: ``all`` gives a degraded episode every listed mode; ``one`` one of them, drawn
            by the episode's seed among those that apply to the task.
        seed: episode ``i`` is seeded with ``seed + i``.
        repo_id: dataset repo id stored in its metadata (default ``local/ag2manip_<Task>``).
        masks: also store the per-frame agent masks.
        agent_hidden: also store every frame rendered without the agent (inpainting ground truth).
        environment_state: also store the objects' joints and poses as ``observation.environment_state``
            (ground truth for ``ag2manip-progress``). Plain ACT takes that key as an input when it is there,
            and the real arm has no such sensor: pass ``false`` for data that trains plain ACT for the arm.
        resume: extend an existing recording in ``output_dir`` (with other ``suboptimal`` flags if wanted:
            e.g. clean episodes first, then degraded ones).
        overwrite: replace an existing recording in ``output_dir`` (swapped in only once the new one is done).
    """

    task: str = "PushDrawer"
    embodiment: str = "fr3"
    episodes: int = 5
    output_dir: Path = Path("outputs/record")
    cameras: str = "front,left,right"
    image_height: int = 128
    image_width: int = 128
    fps: int = 20
    suboptimal: str | None = None
    suboptimal_fraction: float = 1.0
    suboptimal_choice: str = "all"
    seed: int = 0
    repo_id: str | None = None
    masks: bool = True
    agent_hidden: bool = False
    environment_state: bool = True
    resume: bool = False
    overwrite: bool = False


def format_success_table(summaries: list[dict]) -> str:
    lines = ["| task | episodes | successes | success rate | frames | wall s |", "|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(
            f"| {s['task']} | {s['episodes']} | {s['successes']} | {100 * s['success_rate']:.0f} % "
            f"| {s['frames']} | {s['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def run(cfg: RecordConfig) -> list[dict]:
    if cfg.task == "all":
        tasks, roots = task_names(), [cfg.output_dir / name for name in task_names()]
    else:
        tasks, roots = [cfg.task], [cfg.output_dir]
    summaries = []
    for task, root in zip(tasks, roots, strict=True):
        summaries.append(
            record(
                task,
                cfg.episodes,
                root,
                cameras=cfg.cameras,
                image_height=cfg.image_height,
                image_width=cfg.image_width,
                fps=cfg.fps,
                suboptimal=cfg.suboptimal,
                suboptimal_fraction=cfg.suboptimal_fraction,
                seed=cfg.seed,
                repo_id=cfg.repo_id if len(tasks) == 1 else None,
                masks=cfg.masks,
                agent_hidden=cfg.agent_hidden,
                resume=cfg.resume,
                overwrite=cfg.overwrite,
                embodiment=cfg.embodiment,
                environment_state=cfg.environment_state,
                suboptimal_choice=cfg.suboptimal_choice,
            )
        )
    if cfg.task == "all":
        table = {
            "tasks": [{k: s[k] for k in ("task", "episodes", "successes", "success_rate")} for s in summaries]
        }
        (cfg.output_dir / "summary.json").write_text(json.dumps(table, indent=2))
    print(format_success_table(summaries))
    return summaries


@console_script("ag2manip-record")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    run(parse_flags(RecordConfig))


if __name__ == "__main__":
    main()
