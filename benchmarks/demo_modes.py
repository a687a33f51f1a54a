"""How many ways the retargeted demonstrations reach their goal: per (grasp, flipped) choice of the
retargeting planner, how many episodes took it (in the first 20, episodes 20-49 and all) and where the arm
ends (the last frame's joint targets). Reads ``ag2manip-learn``'s dataset and its retargeting summary;
writes JSON.

    .venv/bin/python benchmarks/demo_modes.py --datasets=outputs/levers/learn_PushDrawer/dataset,\\
        outputs/levers/learn_PickBag/dataset --output=benchmarks/results_demo_modes.json
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

SPANS = ((0, 20), (20, 50), (0, None))


def dataset_frames(dataset: Path) -> pd.DataFrame:
    """Every frame row of a LeRobotDataset on disk, in file order."""
    return pd.concat(pd.read_parquet(f) for f in sorted((dataset / "data").rglob("*.parquet")))


def modes(dataset: Path) -> dict:
    summary = json.loads((dataset / "summary.json").read_text())
    choice = {
        a["episode"]: f"grasp {a['plan']['grasp']}{' flipped' if a['plan']['flipped'] else ''}"
        for a in summary["attempts"]
        if a.get("episode") is not None
    }
    frames = dataset_frames(dataset)
    last = frames.groupby("episode_index").tail(1)
    final = {int(e): np.asarray(a) for e, a in zip(last["episode_index"], last["action"], strict=True)}
    episodes = sorted(choice)
    out = {"task": summary["task"], "episodes": len(episodes), "counts": {}, "final_joints": {}}
    for lo, hi in SPANS:
        span = episodes[lo:hi]
        counts = Counter(choice[e] for e in span).most_common()
        out["counts"][f"{lo}-{(hi or len(episodes)) - 1}"] = dict(counts)
    for name in sorted(set(choice.values())):
        ends = np.stack([final[e] for e in episodes if choice[e] == name])
        out["final_joints"][name] = {
            "episodes": len(ends),
            "mean_rad": ends[:, :7].mean(0).round(3).tolist(),
            "std_rad": ends[:, :7].std(0).round(3).tolist(),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--datasets", required=True, help="comma-separated ag2manip-learn dataset folders")
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results_demo_modes.json"))
    args = parser.parse_args()
    results = [modes(Path(d)) for d in args.datasets.split(",")]
    args.output.write_text(json.dumps(results, indent=2))
    for r in results:
        print(r["task"], r["counts"])
        for name, end in r["final_joints"].items():
            print(f"  {name}: {end['episodes']} episodes, joint 1 {end['mean_rad'][0]:+.2f}, "
                  f"joint 7 {end['mean_rad'][6]:+.2f} rad")  # fmt: skip


if __name__ == "__main__":
    main()
