"""Checks of a task file before any training: ``ag2manip-check-task --task_file=my_task.yaml``.

Each check is one line that says what was found; the first failure stops the checks that need it:
the file parses, the scene compiles (with the FR3 and with the proxy), every camera renders a picture, the
start state of every checked seed is unsolved, no moving part starts inside another body, the solved state
satisfies the success predicate and looks different from the start (the goal image guides the proxy only by
what it shows), grasps are found on the movable bodies, and a scripted proxy solves the task from one of them
within the proxy's episode (the ceiling of what PPO can learn there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_ag2manip.proxy.env import ProxyEnv, ProxySettings
from lerobot_ag2manip.proxy.scripted import ScriptedProxy, run_scripted_episode
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, load_scene_spec, movable_bodies
from lerobot_ag2manip.sim.tasks import TaskSpec, register_task_file

# A camera whose grey levels vary less than this (std, 0-255) shows nothing: inside a wall, or at the sky.
MIN_IMAGE_STD = 2.0
# Pixels that change by more than 10 grey levels between start and solved state, at least this share of
# one camera's picture (0.2 %: about 20 pixels at 96 x 96).
MIN_CHANGED_FRACTION = 0.002
# A moving part this deep (m) inside another body at the start is a modelling error: the contact pushes
# back and rubs. (Resting contacts settle 0.1-0.2 mm deep; the first TurnLever hub was 2 mm inside its post,
# and even the oracle reward's proxy turned the lever a third of its quarter turn.)
MAX_START_PENETRATION = 0.001
# Time the solved state is held for predicates that need a duration (lifted and held).
SOLVED_HOLD_S = 5.0


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        return f"[{'ok' if self.ok else 'FAIL'}] {self.name}: {self.detail}"


def check_task_file(
    path: str | Path,
    seeds: int = 5,
    image_size: int = 96,
    cache_dir: str | Path | None = None,
    proxy_settings: ProxySettings | None = None,
) -> list[Check]:
    """Run the checks in order; stops after the first failure (later checks need what it found).

    Args:
        path: the task's YAML file (its scene relative to the file's folder, as ``register_task_file``).
        seeds: reset seeds (0 .. seeds-1) whose start states must all be unsolved.
        image_size: side of the rendered pictures.
        cache_dir: where detected grasps are kept (default ``$AG2MANIP_CACHE/grasps``).
        proxy_settings: the proxy agent and its episode the scripted proxy is checked with (default: the
            defaults; ``ag2manip-learn`` passes its ``--proxy.agent``).
    """
    from lerobot_ag2manip.sim.env import Ag2ManipEnv

    path = Path(path)
    checks: list[Check] = []

    def failed(name: str, detail: str) -> list[Check]:
        checks.append(Check(name, False, detail))
        return checks

    try:
        spec = TaskSpec.from_file(path)
    except FileNotFoundError:
        return failed("parses", f"{path} does not exist")
    except (TypeError, ValueError, KeyError, OSError) as err:  # missing fields arrive as a TypeError
        return failed("parses", f"{path}: {_one_line(err)}")
    except Exception as err:  # noqa: BLE001 - yaml's own errors (bad indentation, tabs)
        return failed("parses", f"{path} is not valid YAML: {_one_line(err)}")
    empty = [name for name in ("success", "solved") if not getattr(spec, name)]
    if empty:
        return failed(
            "parses", f"{path}: no {' and no '.join(empty)} given (see the README's 'Your own task')"
        )
    register_task_file(path)
    checks.append(
        Check("parses", True, f"task {spec.name!r}, scene {spec.scene}, cameras {list(spec.cameras)}")
    )

    try:
        env = Ag2ManipEnv(spec.name, spec.cameras, image_size, image_size, obs_type="pixels_agent_pos")
    except Exception as err:  # noqa: BLE001 - MuJoCo's compiler, a missing body, camera or site
        return failed("compiles", f"the scene with the FR3: {_one_line(err)}")
    try:
        checks.append(Check("compiles", True, f"{env.model.nbody} bodies, {env.model.njnt} joints"))
        env.reset(seed=0)
        start = env.images(hide_agent=True)
        grey_std = {cam: float(image.mean(-1).std()) for cam, image in start.items()}
        blank = {cam: std for cam, std in grey_std.items() if std < MIN_IMAGE_STD}
        if blank:
            return failed(
                "renders",
                f"camera(s) {sorted(blank)} show a uniform picture (grey-level std "
                f"{min(blank.values()):.1f} < {MIN_IMAGE_STD}): inside a wall, or looking away from the "
                "table?",
            )
        checks.append(Check("renders", True, f"{len(start)} cameras at {image_size} px"))

        for seed in range(seeds):
            env.reset(seed=seed)
            if env.success(env.model, env.data, env.control_dt):
                return failed(
                    "start unsolved",
                    f"the start state of seed {seed} already satisfies the success predicate "
                    f"{dict(spec.success)}: widen start_joints / randomize away from it",
                )
        checks.append(Check("start unsolved", True, f"seeds 0-{seeds - 1}"))

        env.reset(seed=0)
        inside = _parts_inside(env.model, env.data, spec)
        if inside:
            part, geom, other, depth = inside[0]
            return failed(
                "parts clear",
                f"part {part!r} starts inside another body ({geom} {1000 * depth:.1f} mm into {other}, "
                f"more than {1000 * MAX_START_PENETRATION:.0f} mm): the contact rubs and brakes it; move it "
                "clear, or exclude the pair in the MJCF (<contact><exclude body1=... body2=.../></contact>)",
            )
        checks.append(Check("parts clear", True, "no moving part starts inside another body"))

        env.reset(seed=0)
        env.set_solved_state()
        if not _holds(env, SOLVED_HOLD_S):
            return failed(
                "solved state",
                f"the solved state {dict(spec.solved)} does not satisfy the success predicate "
                f"{dict(spec.success)} (held {SOLVED_HOLD_S:.0f} s)",
            )
        goal = env.images(hide_agent=True)
        checks.append(Check("solved state", True, "satisfies the success predicate"))
    finally:
        env.close()

    changed = {cam: float(np.mean(np.abs(goal[cam].astype(int) - start[cam]).max(-1) > 10)) for cam in start}
    best = max(changed, key=changed.get)
    if changed[best] < MIN_CHANGED_FRACTION:
        return failed(
            "goal differs",
            f"the solved state looks like the start (at most {100 * changed[best]:.2f} % of the pixels of "
            f"camera {best!r} change, < {100 * MIN_CHANGED_FRACTION:.1f} %): a goal image cannot show the "
            "proxy what to do",
        )
    shares = ", ".join(f"{cam} {100 * share:.1f} %" for cam, share in changed.items())
    checks.append(Check("goal differs", True, f"pixels that change: {shares}"))

    try:
        proxy = ProxyEnv(
            spec.name, spec.cameras[0], settings=proxy_settings, render_reward=False, cache_dir=cache_dir
        )
    except Exception as err:  # noqa: BLE001 - no interactable region, a grasp on an unknown body
        return failed("grasps", _one_line(err))
    bodies = sorted({g.body for g in proxy.grasps})
    # How much play the 8 cm hand leaves around a grasp: what a policy's placement error must stay within.
    narrow, wide = (100 * f([g.width for g in proxy.grasps]) for f in (min, max))
    hand = 100 * GRIPPER_MAX_WIDTH
    play = f"{hand - wide:.1f}-{hand - narrow:.1f} cm of play"
    detail = f"{narrow:.1f}-{wide:.1f} cm wide in the {hand:.0f} cm hand ({play})"
    checks.append(Check("grasps", True, f"{len(proxy.grasps)} on {bodies}, {detail}"))
    try:
        solved = _scripted_solution(proxy)
    finally:
        proxy.close()
    if isinstance(solved, float):
        steps = proxy.settings.episode_steps
        return failed(
            "proxy can solve it",
            f"from none of the {len(proxy.grasps)} grasps does the scripted proxy (straight to the grasp, "
            f"then full force toward the solved state) solve it within the proxy's {steps} steps (best: "
            f"{100 * solved:.0f} % of the way): friction, damping, a stop or a collision holds the part "
            "back, or the episode is too short for it",
        )
    grasp, steps = solved
    checks.append(
        Check("proxy can solve it", True, f"the scripted proxy, from grasp {grasp}, in {steps} steps")
    )
    return checks


def _scripted_solution(proxy) -> tuple[int, int] | float:
    """(grasp, steps to success) of the first grasp from which the scripted proxy solves reset 0 (the state
    the grasps were found in), else the largest share of the way to the solved state any grasp reached."""
    best = 0.0
    for grasp in range(len(proxy.grasps)):
        infos = run_scripted_episode(proxy, seed=0, policy=ScriptedProxy(grasp=grasp))
        steps = next((t + 1 for t, info in enumerate(infos) if info["is_success"]), None)
        if steps is not None:
            return grasp, steps
        start, end = (
            np.linalg.norm(infos[-1][key] - infos[-1]["solved_state"])
            for key in ("start_state", "object_state")
        )
        best = max(best, 1.0 - end / max(start, 1e-9))
    return best


def _parts_inside(model, data, spec: TaskSpec) -> list[tuple[str, str, str, float]]:
    """(part, its geom, the other geom, depth in m) of every contact deeper than ``MAX_START_PENETRATION``
    that involves one of the task scene's moving bodies (not the robot's), deepest first."""
    scene = load_scene_spec(spec.scene).compile()
    parts = {model.body(scene.body(b).name).id for b in movable_bodies(scene)}
    found = []
    for i in range(data.ncon):
        contact = data.contact[i]
        if -contact.dist <= MAX_START_PENETRATION:
            continue
        for mine, other in ((contact.geom1, contact.geom2), (contact.geom2, contact.geom1)):
            body = int(model.geom_bodyid[mine])
            if body in parts:
                names = [model.geom(g).name or f"geom {g}" for g in (mine, other)]
                found.append((model.body(body).name, *names, float(-contact.dist)))
                break
    return sorted(found, key=lambda row: -row[3])


def _holds(env, seconds: float) -> bool:
    """Whether the success predicate holds within ``seconds`` of the objects resting where they are (the
    state is not stepped: predicates that need a duration count the calls' time)."""
    for _ in range(int(np.ceil(seconds / env.control_dt))):
        if env.success(env.model, env.data, env.control_dt):
            return True
    return False


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}".rstrip(": ")
