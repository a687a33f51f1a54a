"""Why an episode failed: a per-step trace of the object's progress and the agent's contacts, and one cause
per failed episode.

The trace, per control step: the objects' progress toward the task's solved state (0 at the start, 1 at the
goal; in task space: joint values and free bodies' centres of mass, as the oracle reward measures it),
whether the agent touches the object (the body the task's object joint moves, and that body's subtree), the
strongest contact between the agent and anything else (the table, a cabinet's carcass) and the body it
pressed on, the gripper width
the action commanded and the one measured after it, and a free object's height above its start.

``classify`` gives a failed episode the first cause that fits, in the order of ``CAUSES``:

- ``dropped``: a free object fell while out of the agent's contact, from at least ``drop_height`` up; the
  record says how (``dropped_by``): ``release`` when, between its last contact and the fall, an action
  asked for the gripper wider than it was (it opened the hand), else ``slip`` (squeezed, and it fell
  anyway);
- ``timed_out_near_goal``: the episode ended with the object at least ``near_goal`` of its way;
- ``collided``: the agent pressed on something other than the object (``collision_force``) for
  ``collision_steps`` control steps; the record names the body (``collided_with``: the one pressed on
  hardest over most of the first such run of steps);
- ``never_reached``: the agent never touched the object;
- ``stopped_short``: the object moved at least ``moved`` of its way toward the goal, then no further;
- ``wrong_contact``: the agent touched the object but never moved it ``moved`` of its way.

The env writes one record per episode when built with ``diagnosis_dir`` (``lerobot-eval
--env.diagnosis_dir=...``: every worker writes its own episodes, named by reset seed), and
``summarize_failures`` turns a folder of records into counts and one example per cause. An episode reset
without a seed is not recorded (its record would have no name).
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from lerobot_ag2manip.fileio import write_file
from lerobot_ag2manip.sim.objects import ObjectState
from lerobot_ag2manip.sim.tasks import TaskSpec, solved_task_space

CAUSES = ("dropped", "timed_out_near_goal", "collided", "never_reached", "stopped_short", "wrong_contact")
RECORD_PREFIX = "episode_seed"
STRIP_FRAMES = 8  # key frames kept per episode for its picture


@dataclass(frozen=True)
class Thresholds:
    """What counts as each cause (see the module's docstring); progress is a fraction of the way."""

    moved: float = 0.1
    near_goal: float = 0.8
    collision_force: float = 20.0  # N, the normal force of one contact
    collision_steps: int = 3
    drop_height: float = 0.02  # m above the start
    drop_fall: float = 0.01  # m per control step (0.2 m/s at 20 Hz)


def classify(trace: dict, success: bool, thresholds: Thresholds = Thresholds()) -> str | None:
    """The cause of a failed episode (None for a success) from its trace: ``progress``, ``touch``,
    ``collision_force`` and, for a free object, ``height``, each a per-step list."""
    if success:
        return None
    t = thresholds
    progress = np.asarray(trace["progress"], dtype=float)
    touch = np.asarray(trace["touch"], dtype=bool)
    if len(progress) == 0:
        return "never_reached"
    if first_fall(trace, t) is not None:
        return "dropped"
    if progress[-1] >= t.near_goal:
        return "timed_out_near_goal"
    if first_collision(trace, t) is not None:
        return "collided"
    if not touch.any():
        return "never_reached"
    if progress.max() >= t.moved:
        return "stopped_short"
    return "wrong_contact"


def first_fall(trace: dict, thresholds: Thresholds = Thresholds()) -> int | None:
    """The first step at which a free object falls out of the agent's contact (None: it never does)."""
    height, t = trace.get("height"), thresholds
    if height is None or len(height) < 2:
        return None
    h, touch = np.asarray(height, dtype=float), np.asarray(trace["touch"], dtype=bool)
    free = ~touch[1:] & ~touch[:-1]
    falling = (h[:-1] >= t.drop_height) & (h[:-1] - h[1:] >= t.drop_fall)
    steps = np.flatnonzero(free & falling)
    return int(steps[0]) if len(steps) else None


def dropped_by(trace: dict, thresholds: Thresholds = Thresholds()) -> str:
    """``release`` if, from the object's last contact before its fall to the fall, an action asked for a
    gripper width above the one measured before it; else ``slip``."""
    fall = first_fall(trace, thresholds)
    touched = np.flatnonzero(np.asarray(trace["touch"][: fall + 1], dtype=bool))
    since = max(1, int(touched[-1]) if len(touched) else 0)
    commanded = np.asarray(trace["gripper_command"][since : fall + 1], dtype=float)
    before = np.asarray(trace["gripper_width"][since - 1 : fall], dtype=float)
    return "release" if np.any(commanded > before) else "slip"


def first_collision(trace: dict, thresholds: Thresholds = Thresholds()) -> int | None:
    """The first step of the agent's first collision: ``collision_steps`` steps in a row at
    ``collision_force`` or more (None: it never collides)."""
    run = 0
    for step, force in enumerate(trace["collision_force"]):
        run = run + 1 if force >= thresholds.collision_force else 0
        if run == thresholds.collision_steps:
            return step - run + 1
    return None


def collided_with(trace: dict, thresholds: Thresholds = Thresholds()) -> str:
    """The body the agent pressed on over most steps of its first collision (``unknown`` for a trace from
    before the bodies were recorded)."""
    bodies, start = trace.get("collision_body"), first_collision(trace, thresholds)
    if bodies is None or start is None:
        return "unknown"
    pressing = np.asarray(trace["collision_force"][start:], dtype=float) >= thresholds.collision_force
    end = start + int(np.argmin(np.append(pressing, False)))
    return Counter(bodies[start:end]).most_common(1)[0][0]


def describe_counts(counts: dict[str, int]) -> str:
    """``{"release": 2, "slip": 1}`` -> ``"release 2, slip 1"`` (a summary's ``dropped_by`` or
    ``collided_with`` counts)."""
    return ", ".join(f"{way} {n}" for way, n in sorted(counts.items()))


class EpisodeTracer:
    """Builds the trace of one episode, a control step at a time (``reset``, then ``step`` after each
    action), for a scene's object joint and agent geoms."""

    def __init__(self, model: mujoco.MjModel, spec: TaskSpec, objects: ObjectState, agent_geoms: np.ndarray):
        self.spec, self.objects = spec, objects
        joint = model.joint(spec.object_joint)
        self.free = int(model.jnt_type[joint.id]) == int(mujoco.mjtJoint.mjJNT_FREE)
        self.body = int(model.jnt_bodyid[joint.id])
        moving = [b for b in range(model.nbody) if _in_subtree(model, b, self.body)]
        self.is_object = np.isin(model.geom_bodyid, moving)
        self.is_agent = np.zeros(model.ngeom, dtype=bool)
        self.is_agent[agent_geoms] = True
        self.body_names = [model.body(b).name or f"body {b}" for b in model.geom_bodyid]  # per geom
        self._force = np.zeros(6)
        self.seed: int | None = None
        self._clear()

    def _clear(self) -> None:
        self.progress: list[float] = []
        self.touch: list[bool] = []
        self.collision_force: list[float] = []
        self.collision_body: list[str | None] = []
        self.gripper_command: list[float] = []
        self.gripper_width: list[float] = []
        self.height: list[float] = []
        self.frames: list[np.ndarray] = []
        self.last_frame: np.ndarray | None = None

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, seed: int | None) -> None:
        """Start a new episode from the env's reset state: the goal is the task's solved state of this
        scene (the object placed as it is now)."""
        self._clear()
        self.seed = seed
        self.start = self.objects.task_space(data)
        self.goal = solved_task_space(model, data, self.spec, self.objects)
        self.start_height = float(data.xipos[self.body, 2])
        self.span = max(float(np.linalg.norm(self.goal - self.start)), 1e-9)

    def step(
        self, model: mujoco.MjModel, data: mujoco.MjData, gripper_command: float, gripper_width: float
    ) -> None:
        """After an action that asked for ``gripper_command`` (m), the gripper now ``gripper_width`` wide."""
        distance = float(np.linalg.norm(self.objects.task_space(data) - self.goal))
        self.progress.append(1.0 - distance / self.span)
        touch, strongest, pressed = False, 0.0, None
        n = data.ncon
        if n:
            g1, g2 = data.contact.geom1[:n], data.contact.geom2[:n]
            agent1, agent2 = self.is_agent[g1], self.is_agent[g2]
            one_agent = agent1 ^ agent2
            other = np.where(agent1, g2, g1)
            touch = bool(np.any(one_agent & self.is_object[other]))
            for i in np.flatnonzero(one_agent & ~self.is_object[other]):
                mujoco.mj_contactForce(model, data, int(i), self._force)
                normal = abs(float(self._force[0]))
                if normal > strongest:
                    strongest, pressed = normal, self.body_names[other[i]]
        self.touch.append(touch)
        self.collision_force.append(round(strongest, 2))
        self.collision_body.append(pressed)
        self.gripper_command.append(round(float(gripper_command), 4))
        self.gripper_width.append(round(float(gripper_width), 4))
        if self.free:
            self.height.append(float(data.xipos[self.body, 2]) - self.start_height)

    @property
    def steps(self) -> int:
        return len(self.progress)

    def keep_frame(self, image: np.ndarray, episode_steps: int) -> None:
        """After ``step``: keep about ``STRIP_FRAMES`` evenly spaced frames, and the latest, for the
        episode's picture."""
        if (self.steps - 1) % max(1, episode_steps // STRIP_FRAMES) == 0:
            self.frames.append(image.copy())
        self.last_frame = image

    def record(self, success: bool, thresholds: Thresholds = Thresholds()) -> dict:
        trace = {
            "progress": [round(p, 4) for p in self.progress],
            "touch": self.touch,
            "collision_force": self.collision_force,
            "collision_body": self.collision_body,
            "gripper_command": self.gripper_command,
            "gripper_width": self.gripper_width,
            "height": [round(h, 4) for h in self.height] if self.free else None,
        }
        cause = classify(trace, success, thresholds)
        return {
            "seed": self.seed,
            "task": self.spec.name,
            "success": bool(success),
            "cause": cause,
            "dropped_by": dropped_by(trace, thresholds) if cause == "dropped" else None,
            "collided_with": collided_with(trace, thresholds) if cause == "collided" else None,
            "steps": len(self.progress),
            "final_progress": round(self.progress[-1], 4) if self.progress else None,
            "max_progress": round(max(self.progress), 4) if self.progress else None,
            "touched": bool(any(self.touch)),
            "max_collision_force": max(self.collision_force, default=0.0),
            "thresholds": asdict(thresholds),
            "trace": trace,
        }

    def write(self, directory: Path, success: bool) -> Path:
        """The record as ``<directory>/episode_seed<seed>.json`` (and its key frames as ``.png``), each
        written beside and moved into place."""
        from PIL import Image

        directory.mkdir(parents=True, exist_ok=True)
        stem = directory / f"{RECORD_PREFIX}{self.seed}"
        if self.frames:
            strip = np.concatenate([*self.frames[:STRIP_FRAMES], self.last_frame], axis=1)
            write_file(stem.with_suffix(".png"), lambda tmp: Image.fromarray(strip).save(tmp, format="PNG"))
        record = json.dumps(self.record(success))
        write_file(stem.with_suffix(".json"), lambda tmp: tmp.write_text(record))
        return stem.with_suffix(".json")


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = int(model.body_parentid[body])
    return body == root


def summarize_failures(directory: Path, seeds: list[int] | None = None) -> dict:
    """Counts of the causes over the records in ``directory`` (only ``seeds`` when given), and per cause
    the seed and picture of its first example. A missing record is an error, not a success."""
    records = {}
    for path in sorted(Path(directory).glob(f"{RECORD_PREFIX}*.json")):
        record = json.loads(path.read_text())
        records[record["seed"]] = record
    wanted = sorted(records) if seeds is None else list(seeds)
    missing = [s for s in wanted if s not in records]
    if missing:
        raise FileNotFoundError(f"{directory}: no diagnosis record for reset seeds {missing[:5]}")
    chosen = [records[s] for s in wanted]
    causes = Counter(r["cause"] for r in chosen if not r["success"])
    drops = Counter(r.get("dropped_by") or "unknown" for r in chosen if r["cause"] == "dropped")
    pressed = Counter(r.get("collided_with") or "unknown" for r in chosen if r["cause"] == "collided")
    examples = {}
    for record in chosen:
        cause = record["cause"]
        if cause is not None and cause not in examples:
            picture = Path(directory) / f"{RECORD_PREFIX}{record['seed']}.png"
            examples[cause] = {"seed": record["seed"], "picture": str(picture) if picture.is_file() else None}
    return {
        "episodes": len(chosen),
        "successes": sum(r["success"] for r in chosen),
        "failures": sum(not r["success"] for r in chosen),
        "causes": {cause: causes.get(cause, 0) for cause in CAUSES},
        "dropped_by": dict(sorted(drops.items())),
        "collided_with": dict(sorted(pressed.items())),
        "examples": examples,
    }
