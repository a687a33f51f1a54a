"""The page a person reads first: ``report.html`` in the run directory (pictures in ``report/``).

Goal image, the proxy's reward curve and rollout, a retargeted FR3 episode, a policy rollout from
``lerobot-eval``, success per stage, stage timings and the command that deploys the checkpoint. Written
after every run, finished or not, from what exists.
"""

from __future__ import annotations

import html
import logging
import os
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.sim.diagnosis import describe_counts

log = logging.getLogger(__name__)
STRIP_FRAMES = 5
STAGE_LABELS = {
    "goal": "goal image",
    "proxy": "proxy skill (PPO)",
    "retarget": "retarget to FR3",
    "mask": "agent-agnostic copy",
    "train": "lerobot-train",
    "eval": "lerobot-eval",
}


def write_report(run, summary: dict) -> Path:
    """Write ``report.html`` (and its pictures) for ``run`` (a ``run.LearnRun``)."""
    out, pictures = run.out, run.dirs["report"]
    pictures.mkdir(parents=True, exist_ok=True)
    _plot_stages(summary, pictures / "stages.png")
    eval_videos = summary["stages"].get("eval", {}).get("videos") or sorted(
        str(p) for p in (run.dirs["eval"] / "videos").glob("**/*.mp4")
    )
    videos = {
        "proxy": run.dirs["proxy"] / "rollout.mp4",
        "retarget": run.dirs["dataset"] / "retarget.mp4",
        "policy": Path(eval_videos[0]) if eval_videos else None,
    }
    strips = {name: _strip(path, pictures / f"{name}_frames.png") for name, path in videos.items()}

    def rel(path: Path | None) -> str | None:
        return None if path is None or not Path(path).is_file() else os.path.relpath(path, out)

    sections = [
        _section("Goal image", _img(rel(run.dirs["goal"] / "policy.png"), "goal", 192), _goal_note(summary)),
        _section(
            "Proxy skill: reward curve and a rollout",
            _img(rel(run.dirs["proxy"] / "reward_curve.png"), "reward curve", 480)
            + _media(rel(videos["proxy"]), rel(strips["proxy"])),
            _stage_note(summary, "proxy"),
        ),
        _section(
            "Retargeted FR3 episode (proxy left, FR3 right)",
            _media(rel(videos["retarget"]), rel(strips["retarget"]))
            + _img(rel(run.dirs["dataset"] / "object_path.png"), "object path", 420),
            _stage_note(summary, "retarget"),
        ),
        _section(
            "Policy rollout (lerobot-eval)",
            _media(rel(videos["policy"]), rel(strips["policy"])),
            _stage_note(summary, "eval"),
        ),
        _section(
            "Why policy episodes failed",
            failures_table(summary, rel),
            "One cause per failed evaluation episode, from its object and robot state (the first that fits, "
            "in this order; see <code>lerobot_ag2manip/sim/diagnosis.py</code>); each picture is one such "
            "episode's key frames. Every episode's trace: <code>eval/episodes/</code>.",
        ),
        _section(
            "Success per stage and timings",
            _img(rel(pictures / "stages.png"), "stages", 760),
            _table(summary),
        ),
        _section("Deploy on a Franka FR3", _deploy(summary), ""),
    ]
    status = (
        "finished"
        if summary["completed"]
        else f"stopped: {html.escape(summary['failure'] or 'interrupted before the last stage')}"
    )
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>ag2manip-learn {html.escape(summary['task'])}</title><style>{_CSS}</style></head><body>"
        f"<h1>ag2manip-learn: {html.escape(summary['task'])} ({html.escape(summary['camera'])} camera)</h1>"
        f"<p class='status'>{status}. Policy success in lerobot-eval: "
        f"<b>{_pc(summary['success']['policy'])}</b> &middot; proxy {_pc(summary['success']['proxy'])}"
        f" &middot; retargeted {_pc(summary['success']['retargeted'])}."
        " Machine-readable: <code>summary.json</code>.</p>" + "".join(sections) + "</body></html>"
    )
    path = out / "report.html"
    write_file(path, lambda tmp: tmp.write_text(page))
    return path


def _strip(video: Path | None, path: Path) -> Path | None:
    """A few evenly spaced frames of ``video`` side by side (a picture for viewers that play no video)."""
    from lerobot_ag2manip.datasets.convert import ClipReadError, read_video

    if video is None or not video.is_file():
        return None
    try:
        frames, _ = read_video(video)
    except ClipReadError as err:
        log.warning("report: no frames from %s (%s)", video, err)
        return None
    picks = np.linspace(0, len(frames) - 1, min(STRIP_FRAMES, len(frames))).round().astype(int)
    Image.fromarray(np.concatenate([frames[i] for i in picks], axis=1)).save(path)
    return path


def _plot_stages(summary: dict, path: Path) -> None:
    stages = summary["stages"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.2))
    bars = {
        "proxy\neval": summary["success"]["proxy"],
        "proxy\nrollouts": stages.get("retarget", {}).get("proxy_success_rate"),
        "FR3\nretargeted": summary["success"]["retargeted"],
        "policy\nlerobot-eval": summary["success"]["policy"],
    }
    names = list(bars)
    values = [100 * v if v is not None else 0.0 for v in bars.values()]
    left.bar(names, values, color=["#8fb8de", "#8fb8de", "#f4a259", "#5b8e7d"])
    for x, (v, raw) in enumerate(zip(values, bars.values(), strict=True)):
        left.text(x, v + 2, "not run" if raw is None else f"{v:.0f}%", ha="center", fontsize=9)
    left.set_ylim(0, 110)
    left.set_ylabel("success (%)")
    left.set_title("success per stage")
    labels = [STAGE_LABELS[n] for n in stages]
    right.barh(labels, [stages[n]["wall_s"] for n in stages], color="#888")
    right.invert_yaxis()
    right.set_xlabel("wall seconds (all runs of the stage)")
    right.set_title(f"timings (total {sum(s['wall_s'] for s in stages.values()) / 60:.1f} min)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _pc(value: float | None) -> str:
    return "not run" if value is None else f"{100 * value:.0f} %"


def _img(src: str | None, alt: str, width: int) -> str:
    if src is None:
        return f"<p class='missing'>({alt}: not produced)</p>"
    return f"<img src='{html.escape(src)}' alt='{alt}' width='{width}'>"


def _media(video: str | None, strip: str | None) -> str:
    parts = []
    if video is not None:
        parts.append(f"<video src='{html.escape(video)}' controls loop muted width='512'></video>")
    parts.append(_img(strip, "key frames", 760))
    return "".join(parts)


def _section(title: str, body: str, note: str) -> str:
    return f"<section><h2>{title}</h2>{body}<div class='note'>{note}</div></section>"


def _goal_note(summary: dict) -> str:
    source = summary["goal_image"]
    if source == "rendered":
        return "The task's agent-free render of its solved state (no --goal_image given)."
    return f"From <code>{html.escape(source)}</code>, centre-cropped and resized where it had another size."


def _stage_note(summary: dict, name: str) -> str:
    s = summary["stages"].get(name)
    if not s or s["status"] != "done":
        return "Not run."
    if name == "proxy":
        first = s.get("first_training_success")
        when = f"; first training success after {first['wall_s']:.0f} s" if first else ""
        return (
            f"{s['steps']} PPO steps in {s['train_wall_s']:.0f} s ({s['steps_per_s']} steps/s){when}; "
            f"{100 * s['eval_success_rate']:.0f} % of {s['eval_episodes']} deterministic evaluation episodes."
        )
    if name == "retarget":
        corrected = s.get("place_corrected")  # runs before place corrections lack it
        again = f", {corrected} planned again to set the body down where the proxy had" if corrected else ""
        replanned = s.get("slip_replanned")  # and before slips were replanned
        again += f", {replanned} planned again without a hold that slipped" if replanned else ""
        return (
            f"{s['attempts_total']} proxy rollouts from fresh seeds: {100 * s['proxy_success_rate']:.0f} % "
            f"succeeded, {100 * s['retargeted_success_rate']:.0f} % reproduced by the FR3 (loss "
            f"{s['loss_points']} points{again}); {s['episodes']} episodes, {s['frames']} frames in the "
            "dataset."
        )
    return (
        f"{s['pc_success']:.1f} % success over {s['n_episodes']} episodes (reset seeds {s['seeds'][0]}–"
        f"{s['seeds'][1]}, none used by an earlier stage); the number is LeRobot's, from "
        "<code>eval/eval_info.json</code>."
    )


HOW = {"dropped": "dropped_by", "collided": "collided_with"}  # a cause -> its summary's counts of how


def failures_table(summary: dict, rel: Callable[[str], str]) -> str:
    """The report's table of failed evaluation episodes by cause (how the dropped ones fell, what the
    colliding ones pressed on), with one example's frames each; ``rel`` makes a picture's path relative to
    the page."""
    failures = summary["stages"].get("eval", {}).get("failures")
    if not failures:
        return "<p class='missing'>(no evaluation yet)</p>"
    if not failures["failures"]:
        return f"<p>None: all {failures['episodes']} episodes succeeded.</p>"
    rows = []
    for cause, count in failures["causes"].items():
        example = failures["examples"].get(cause)
        picture = _img(rel(example["picture"]), cause, 600) if example and example["picture"] else ""
        seed = f"<br>reset seed {example['seed']}" if example else ""
        how = failures.get(HOW.get(cause, ""))
        count = f"{count} ({describe_counts(how)})" if how else count
        rows.append(f"<tr><td>{cause.replace('_', ' ')}{seed}</td><td>{count}</td><td>{picture}</td></tr>")
    return (
        f"<p>{failures['failures']} of {failures['episodes']} episodes failed.</p><table>"
        f"<tr><th>cause</th><th>episodes</th><th>one of them</th></tr>{''.join(rows)}</table>"
    )


def _table(summary: dict) -> str:
    rows = "".join(
        f"<tr><td>{STAGE_LABELS[name]}</td><td>{s['status']}</td><td>{s['wall_s']:.0f}</td><td>{s['runs']}</td></tr>"
        for name, s in summary["stages"].items()
    )
    return f"<table><tr><th>stage</th><th>status</th><th>wall s</th><th>runs</th></tr>{rows}</table>"


def _deploy(summary: dict) -> str:
    """What goes to a real FR3 and how: the retargeted episodes always; the policy only where its camera
    sees what the renders showed."""
    parts = []
    if summary.get("replay_record_command"):
        parts.append(
            "<p><b>The retargeted episodes</b> (<code>dataset/</code>, FR3 joint targets) play on the arm as "
            "they are: <code>lerobot-replay</code> plays one, and <code>ag2manip-replay-record</code> plays "
            "them all while recording the arm's own cameras, into a LeRobotDataset of real images to train "
            "the policy on (set the arm's address and cameras, with the scene laid out as the simulated "
            "one):</p>"
            f"<pre>{html.escape(summary['replay_record_command'])}</pre>"
        )
    if not summary["deploy_command"]:
        parts.append("<p class='missing'>(no trained checkpoint yet)</p>")
        return "".join(parts)
    parts.append(
        "<p><b>The policy</b> is a normal LeRobot checkpoint: <code>"
        f"{html.escape(summary['checkpoint'])}</code>. It has seen rendered images only, so on the arm it "
        "can work only where its camera's images resemble the training renders (viewpoint, layout, look); "
        "otherwise train it on the replay-recorded dataset above. On the arm:</p>"
        f"<pre>{html.escape(summary['deploy_command'])}</pre>"
    )
    return "".join(parts)


_CSS = (
    "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
    "section{margin:1.5em 0;border-top:1px solid #ddd}img,video{display:block;margin:.5em 0;"
    "image-rendering:auto}pre{background:#f4f4f4;padding:.8em;white-space:pre-wrap}"
    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}"
    ".missing{color:#999}.status{font-size:1.1em}.note{margin:.5em 0}"
)
