"""``ag2manip-mask``: a LeRobotDataset in, its agent-agnostic copy out (agent masked and inpainted).

ag2manip-mask --input_root=data/push_drawer --output_dir=data/push_drawer_agnostic
ag2manip-mask --input_root=... --masker=provided --masks_dir=my_masks --inpainter=flow --dilation_px=4
ag2manip-mask --input_root=... --inpainter=my_adapters/propainter.py:load --inpainter_checkpoint=ckpt.pth
ag2manip-mask --input_root=data/my_videos --output_dir=data/my_videos_agnostic --masker=person  # real video
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_ag2manip.datasets.agent_agnostic import make_agent_agnostic
from lerobot_ag2manip.datasets.person import PersonMaskSettings
from lerobot_ag2manip.datasets.silhouette import CameraPose
from lerobot_ag2manip.scripts import console_script, parse_flags
from lerobot_ag2manip.sim.tasks import get_task


@dataclass
class MaskConfig:
    """Flags of ``ag2manip-mask``.

    Attributes:
        input_root: the input LeRobotDataset's root folder.
        output_dir: where the agent-agnostic dataset is written (must not exist or be empty).
        repo_id: the input's repo id (default ``local/<folder name>``).
        output_repo_id: the output's repo id (default ``<repo_id>_agent_agnostic``).
        cameras: comma-separated cameras to process (default: every camera); the others are left out of the
            output (copied, they would still show the agent).
        masker: ``simulation`` (masks recorded with the dataset), ``provided`` (``masks_dir``, same layout:
            ``agent_masks/episode_XXXXXX.npz``, per camera a bit-packed (T, H, W) array) or
            ``robot_silhouette`` (the FR3 rendered from observation.state through calibrated cameras) or
            ``person`` (a person's body and hands found in the frames by MediaPipe's models, for real human
            video with no other input; the masks are kept in the output's ``agent_masks/``).
        masks_dir: folder of provided masks.
        camera_poses: JSON ``{camera: {pos, xyaxes, fovy}}`` in the robot base frame, for robot_silhouette.
        scene_cameras: instead of camera_poses, take the cameras of a simulated task (e.g. ``PushDrawer``).
        dilation_px: how far masks grow before inpainting (agent edges and shadows go too).
        inpainter: ``temporal`` (static cameras), ``flow`` (moving cameras, DIS optical flow), ``spatial``,
            or ``module:factory`` / ``file.py:factory``: a learned one (docs/learned_inpainters.md).
        inpainter_checkpoint: local weights file handed to a learned inpainter's factory.
        person: the ``person`` masker's settings (``--person.smoothing``, ``--person.hands``, ...; see
            ``lerobot_ag2manip.datasets.person.PersonMaskSettings``).
        device: where a learned inpainter runs (``cpu``, ``cuda``, ...).
        resume: continue an interrupted job (same input and settings): finished episodes are not redone.
    """

    input_root: Path = Path("outputs/record")
    output_dir: Path = Path("outputs/agent_agnostic")
    repo_id: str | None = None
    output_repo_id: str | None = None
    cameras: str | None = None
    masker: str = "simulation"
    masks_dir: Path | None = None
    camera_poses: Path | None = None
    scene_cameras: str | None = None
    dilation_px: int = 2
    inpainter: str = "temporal"
    inpainter_checkpoint: Path | None = None
    person: PersonMaskSettings = field(default_factory=PersonMaskSettings)
    device: str = "cpu"
    resume: bool = False


def _camera_poses(cfg: MaskConfig) -> dict[str, CameraPose] | None:
    if cfg.camera_poses is not None:
        return CameraPose.load(cfg.camera_poses)
    if cfg.scene_cameras is not None:
        spec = get_task(cfg.scene_cameras)
        return {cam: CameraPose.from_scene(spec.scene, cam) for cam in spec.cameras}
    return None


def run(cfg: MaskConfig) -> dict:
    summary = make_agent_agnostic(
        cfg.input_root,
        cfg.output_dir,
        repo_id=cfg.repo_id,
        cameras=[c.strip() for c in cfg.cameras.split(",")] if cfg.cameras else None,
        masker=cfg.masker,
        masks_dir=cfg.masks_dir,
        camera_poses=_camera_poses(cfg),
        dilation_px=cfg.dilation_px,
        inpainter=cfg.inpainter,
        output_repo_id=cfg.output_repo_id,
        inpainter_checkpoint=cfg.inpainter_checkpoint,
        device=cfg.device,
        resume=cfg.resume,
        person=cfg.person,
    )
    print(json.dumps(summary, indent=2))
    return summary


@console_script("ag2manip-mask")
def main() -> None:
    run(parse_flags(MaskConfig))


if __name__ == "__main__":
    main()
