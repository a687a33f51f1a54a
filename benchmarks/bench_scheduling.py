"""What a video encoder's real-time priority does to everything else (root only).

As root, SVT-AV1 (LeRobot's default video encoder) leaves the thread that encoded a video in SCHED_FIFO at
priority 99, and a process started from that thread inherits it. This starts two CPU-bound "other work"
processes (one per core, the normal scheduler), then two CPU-bound children for a few seconds (what
lerobot-eval's env workers are) three ways: none, started after an AV1 encode in this thread (the fault),
and started after ``fileio.normal_scheduling()`` (the fix); and counts how much work the other processes got
done meanwhile.

    .venv/bin/python benchmarks/bench_scheduling.py --output=benchmarks/results_scheduling.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import av
import numpy as np

from lerobot_ag2manip.fileio import normal_scheduling

# Counts loop turns until the deadline; prints the count.
WORK = "import sys,time\nend=time.time()+float(sys.argv[1]);n=0\nwhile time.time()<end: n+=1\nprint(n)"
POLICIES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}


def encode_av1(path: Path) -> None:
    """A bare SVT-AV1 encode of five 64 x 64 frames in this thread (tests/test_record.py shows the fault)."""
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libsvtav1", rate=20)
        stream.width = stream.height = 64
        stream.pix_fmt = "yuv420p"
        for level in range(5):
            frame = av.VideoFrame.from_ndarray(np.full((64, 64, 3), 40 * level, np.uint8), format="rgb24")
            container.mux(stream.encode(frame))
        container.mux(stream.encode())


def start_other_work(seconds: float) -> list[subprocess.Popen]:
    """One CPU-bound process per core for ``seconds``: the machine's normal work, on the normal scheduler
    whatever this thread's is."""
    return [
        subprocess.Popen(
            [sys.executable, "-c", WORK, str(seconds)], stdout=subprocess.PIPE, preexec_fn=normal_scheduling
        )
        for _ in range(os.cpu_count() or 1)
    ]


def turns_per_s(others: list[subprocess.Popen], seconds: float) -> float:
    """The loop turns per second that ``start_other_work``'s processes got done, once they end."""
    return sum(int(p.communicate()[0]) for p in others) / seconds


def other_work_done(children: int, seconds: float) -> float:
    """Loop turns per second of one normal process per core while ``children`` busy ones run beside them
    (for the same seconds)."""
    others = start_other_work(seconds + 1.0)
    busy = [subprocess.Popen([sys.executable, "-c", WORK, str(seconds)], stdout=subprocess.PIPE)
            for _ in range(children)]  # fmt: skip
    for p in busy:
        p.communicate()
    return turns_per_s(others, seconds)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name("results_scheduling.json"))
    args = parser.parse_args()
    if os.geteuid() != 0:
        raise SystemExit("run as root: without the privilege the encoder cannot raise its thread's priority")
    children = os.cpu_count() or 1
    runs: dict[str, list[float]] = {
        "no children": [],
        "after an AV1 encode": [],
        "after normal_scheduling": [],
    }
    policy = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):  # interleaved, so that drift in the machine's load hits each alike
            runs["no children"].append(other_work_done(0, args.seconds))
            encode_av1(Path(tmp) / "a.mp4")
            policy["after an AV1 encode"] = POLICIES.get(os.sched_getscheduler(0), "other")
            runs["after an AV1 encode"].append(other_work_done(children, args.seconds))
            normal_scheduling()
            policy["after normal_scheduling"] = POLICIES.get(os.sched_getscheduler(0), "other")
            runs["after normal_scheduling"].append(other_work_done(children, args.seconds))
    base = statistics.median(runs["no children"])
    rows = {
        name: {
            "children_policy": policy.get(name, "—"),
            "other_work_per_s": statistics.median(values),
            "share_of_alone": statistics.median(values) / base,
            "repeats": values,
        }
        for name, values in runs.items()
    }
    result = {"cpus": os.cpu_count(), "platform": platform.platform(), "seconds": args.seconds, "rows": rows}
    args.output.write_text(json.dumps(result, indent=2))
    print("| children started | their scheduler | other work (loop turns/s, median) | share of alone |")
    print("|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['children_policy']} | {r['other_work_per_s']:,.0f} | {r['share_of_alone']:.2f} |"
        )


if __name__ == "__main__":
    main()
