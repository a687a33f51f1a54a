"""``ag2manip-progress``: task-progress consistency of one or more encoders on LeRobotDatasets (Table II).

ag2manip-progress --datasets=data/fr3/PushDrawer,data/fr3/PickBag \
  --encoders=ours=enc/ours/encoder,r3m=enc/r3m/encoder,random
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from lerobot_ag2manip.datasets.frames import camera_keys, check_dataset_root, load_clips
from lerobot_ag2manip.encoder.modeling_encoder import load_encoder, parse_encoders
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.progress.consistency import evaluate_progress, format_report, plot_curves, summarize
from lerobot_ag2manip.scripts import console_script, parse_flags


@dataclass
class ProgressConfig:
    """Flags of ``ag2manip-progress``.

    Attributes:
        datasets: comma-separated LeRobotDataset roots (one task each, or several: rows group by task string).
        encoders: comma-separated ``name=path`` (a directory or Hub id for from_pretrained); ``random`` (or
            ``random=random:SEED``) is an untrained network, the floor.
        camera: a camera name / key, or ``all``.
        goal_image: a goal image (PNG/JPG) used for every clip instead of each clip's last frame.
        output_dir: progress.json (per clip), progress.md (the tables), curves.png. Recordings with
            ``observation.environment_state`` also get the ground-truth columns (oracle ceiling, the
            moving part, Pearson with object progress; see ``progress/consistency.py``).
        device: where the encoders run.
    """

    datasets: str = ""
    encoders: str = "random"
    camera: str = "all"
    goal_image: Path | None = None
    output_dir: Path = Path("outputs/progress")
    device: str = "cpu"


def camera_image_shape(roots: list[Path], camera: str) -> tuple[int, int, int]:
    """The one (H, W, 3) of the chosen cameras in every dataset: a goal image is checked against it."""
    shapes = set()
    for root in roots:
        check_dataset_root(root)
        info = json.loads((root / "meta" / "info.json").read_text())
        shapes |= {tuple(info["features"][key]["shape"]) for key in camera_keys(info, camera, root)}
    if len(shapes) != 1:
        raise ValueError(
            f"goal_image: the chosen cameras have {len(shapes)} image sizes {sorted(shapes)}: one goal image "
            "fits one size; pass --camera=<one camera>"
        )
    return shapes.pop()


def run(cfg: ProgressConfig) -> dict:
    encoders = {name: load_encoder(path, cfg.device) for name, path in parse_encoders(cfg.encoders).items()}
    sizes = {e.config.image_size for e in encoders.values()}
    roots = [Path(p.strip()) for p in cfg.datasets.split(",") if p.strip()]
    if not roots:
        raise ValueError("datasets is empty: pass --datasets=ROOT[,ROOT...]")
    goal = None
    if cfg.goal_image is not None:
        goal = {"*": read_goal_image(cfg.goal_image, camera_image_shape(roots, cfg.camera), resize=True)}
    rows = []
    for size in sorted(sizes):  # decode once per input size the encoders need
        clips, skipped = load_clips(roots, cfg.camera, size)
        chosen = {n: e for n, e in encoders.items() if e.config.image_size == size}
        rows += evaluate_progress(chosen, clips, goal)
    summary = summarize(rows)
    table = format_report(summary)
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    (cfg.output_dir / "progress.json").write_text(json.dumps({"summary": summary, "clips": rows}))
    (cfg.output_dir / "progress.md").write_text(table + "\n")
    plot_curves(rows, cfg.output_dir / "curves.png")
    print(table)
    return {"summary": summary, "rows": rows, "skipped_clips": skipped}


@console_script("ag2manip-progress")
def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    run(parse_flags(ProgressConfig))


if __name__ == "__main__":
    main()
