"""Turn a proxy trajectory into FR3 joint targets (paper Sec. III-D, checked instead of assumed).

The proxy held one grasp of one body and moved that body along a path. The FR3 takes a grasp of the same
body (the one it can follow best over the whole path, not necessarily the proxy's), then:

    approach  start pose -> pre-grasp (backed off along the approach axis), hand clear of every object
    descend   pre-grasp -> grasp, fingers open
    close     the gripper closes to a little under the grasp width
    follow    the TCP keeps its pose in the held body's frame while the body follows its recorded path
    hold      stay, so a lift is held and a push settles
    release   (tasks judged with the object at rest: MoveBasket) open, then retreat along the approach axis

Where a released body is set down short of where the proxy left it, ``plan_and_check`` (execute.py) plans
again with the miss added to the body's path.

Every control step is one IK step under the joint limits, the joint-speed cap and collision avoidance; a
segment's clock waits while the TCP lags its target by more than ``lag_tolerance`` (time scaling), so the
speed cap never has to be broken to keep up.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from lerobot_ag2manip.geometry import Pose, axis_angle_quat, interpolate_pose, min_jerk, pose_error
from lerobot_ag2manip.proxy.grasps import Grasp
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory
from lerobot_ag2manip.retarget.timing import retime, sample
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.ik import ArmIK
from lerobot_ag2manip.sim.scene import GRIPPER_MAX_WIDTH, HOME_ARM_QPOS
from lerobot_ag2manip.sim.scripted.fr3 import MAX_JOINT_SPEED

# Tasks judged with the object at rest and let go of: the FR3 must set it down and open.
RELEASE_PREDICATES = ("rests_in_zone",)
# A parallel gripper is symmetric about its approach axis: each grasp is tried as detected and turned by pi.
_FLIP = Pose(np.zeros(3), np.diag([-1.0, -1.0, 1.0]))
# Closed Franka fingertips reach about 1 cm either side of the TCP; pushing keeps 3 mm more from the surface.
PUSH_CLEARANCE = 0.013
# A robot geom pressed this far (m) into something it may not touch is a collision.
PENETRATION = 0.003
# Scripted PushBlock episodes (benchmarks/grasp_tilt.py) switch from a side grasp 1 rad off vertical to a
# top grasp at 20 mm/rad and more; PickBag's and MoveBasket's holds stay the same up to 80.
TILT_COST = 20.0
# Where the FR3 set PushBlock's block down outside its zone, it lay a median 1.1-1.6 cm from where the proxy
# had left it (the arm lags a load it drags); one correction of the path brings most within a few mm.
PLACE_TOLERANCE = 0.005
# Where ``withdraw_cost`` prices it, a hold whose path runs out of its fingers for more than this share is
# worth turning (``turns_deg``).
WITHDRAW_TURN = 0.1


@dataclass
class RetargetSettings:
    """How a proxy trajectory becomes FR3 motion.

    Attributes:
        pregrasp_distance: how far the pre-grasp pose backs off along the approach axis (m).
        approach_speed: TCP speed from the start pose to the pre-grasp (m/s); rotation at most 1 rad/s.
        descend_speed: TCP speed from the pre-grasp to the grasp (m/s).
        close_s: time to close the gripper (s).
        close_margin: the gripper closes to the grasp width minus this (m), so it squeezes.
        time_scale: the object's path takes at least ``time_scale`` times the proxy's time.
        follow_speed: the TCP's average speed along the object's path at most (m/s).
        past_success_s: how much of the proxy's path after its first success is followed too (s of proxy
            time): the predicate first holds at its margin (a drawer 2 cm open), the proxy pushes on.
        hold_s: time the final pose is held after the path (s).
        record_after_success: the recording plays the plan on after the predicate first holds, for as long
            as it holds: the push past the margin (``past_success_s``) and the final hold (``hold_s``) are
            in the demonstrations. Off (the default), each ends at its first success, 16-31 frames before
            the end of a novel task's plans, with the object at its margin. On, the novel tasks' policies
            stopped short a third less often and missed or pressed more often: 61.3 % against 64.3 over
            10 paired runs (BENCHMARKS, "the demonstrations past their first success").
        release_s: time to open the gripper where the task needs a release (s).
        retreat_distance: how far the TCP backs off along the approach axis after a release (m).
        max_joint_speed: the joint-speed cap of the IK (rad/s): the recorder's, so recordings replay on a real
            FR3.
        max_joint_acceleration: the plan is timed so that no arm joint accelerates faster (rad/s^2; the same
            path, slower where it starts, stops or turns: ``timing.retime``); ``None`` plays the IK's ticks
            as planned, where a segment starts and stops within one tick.
        collision_margin: distance the IK keeps between the robot and the scene (m).
        lag_tolerance: TCP lag (m) above which a segment's clock waits for the arm.
        reach_tolerance: a waypoint whose TCP error stays above this (m) is unreachable.
        rotation_tolerance: the same for the orientation (rad).
        candidates: grasps planned in full, best screened first, until one is followed without an
            unreachable waypoint.
        home_posture_cost: mm of IK error that one radian of distance from the home posture weighs when
            ranking candidates (the arm's joints, summed, averaged over the screened waypoints). Without it
            near-ties of a few mm decide the way round episode by episode, and the demonstrations of one
            task end up to 3 rad apart at the base and the wrist (``benchmarks/demo_modes.py``): a policy
            then has to learn several modes.
        same_hold_cost: mm of IK error added to a candidate that holds the body otherwise than most of the
            dataset's successful episodes so far (``Retargeter.history``), so that symmetric near-ties (a
            bag grasped either way round) go one way throughout.
        slipped_hold_cost: mm of IK error added to a door's or drawer's candidate whose hold slipped in more
            of the dataset's episodes so far than it held (``HoldRecord.slipping``): a hold is judged by its
            execution checks. PullTray seed 2's grip bar slips out of the fingers held turned +30 degrees or
            not turned; without the memory every episode that screened those first tried them again.
        holds: how doors and drawers may be held, in order of preference: ``grasp`` (close the gripper on a
            detected grasp) and ``push`` (closed fingers against the surface in front of it). Free objects
            are always grasped.
        screen_points: waypoints of the object's path checked per grasp when screening.
        tilt_cost: mm of IK error that one radian of a free body's grasp approach away from straight down
            weighs. Held from above, the fingers close in free space over the body; a grasp low on the
            side brings the fingertips down beside it, millimetres above the table it stands on. Doors
            and drawers are held where their handle is, and pay nothing.
        place_corrections: where the FR3 sets a released free body down (the execution check times out)
            more than ``place_tolerance`` from where the proxy left it (xy), the plan is made again with
            the miss added to the body's path, at most this many times (``execute.plan_and_check``).
        place_tolerance: the miss (m) that is left alone.
        slip_replans: where the execution check finds a door's or drawer's grasp slipped (the part moved in
            the fingers), the plan is made again without that hold, at most this many times: a slip is
            judged by playing the plan, not predicted (``withdraw_cost``). Not where the hold that slipped is
            the dataset's usual one: OpenBox seed 2's replans added 2 episodes of another grasp to its 41,
            and that policy scored 50 % where it scored 84. Free bodies are left as they were tuned.
        clearance: the room (m) the open hand at a door's or drawer's grasp should have from everything
            but the part it holds (every candidate reports its own, ``clearance_m``, up to this): about the
            trained policy's TCP error in the grasp phase (1.8-2.2 cm, BENCHMARKS, "the weighting paired on
            the same data").
        clearance_cost: mm of IK error that one mm of room short of ``clearance`` weighs (free bodies pay
            nothing: their fingertips come down beside the table they stand on, which ``tilt_cost``
            weighs). Off by default: priced at 2, with ``withdraw_cost`` 50 and ``turn_below`` 0.02, it
            gave PullTray seed 2's policy 92 % where it had 54 and lost everywhere else on OpenBox and
            PullTray: 43.6 % against 58.4 over their 6 paired runs (BENCHMARKS, "Room for the hand").
            Unpriced (0), room decides only where the best hold touches (``turn_below``): there the holds
            with room (``Candidate.has_room``: the full ``clearance``, or the dataset's usual turned hold)
            that have not slipped come first, and a turned grasp is kept only with room.
        withdraw_cost: mm of IK error that a door's or drawer's path weighs where all of it runs out of the
            fingers (the share of the grasp point's path against the approach axis, 0-1, ``withdraw``): a
            parallel gripper holds against that by pad friction only. Priced, such a path (over a tenth)
            also has its grasps turned. It is a poor predictor of a slip: PullTray's grasp 30 degrees toward
            the chest (a share of 0.49) slipped in 7 of 8 execution checks, another run's usual hold (0.67)
            in none of 43.
        turns_deg: where the best screened hold of a door or drawer keeps less room than ``turn_below``, none
            is reachable or the dataset holds it turned already, every grasp is screened again turned about
            its jaw axis by these angles (degrees): the same two contacts, approached from another side (the
            detected approach is the freest for a hand alone). ``()`` turns none.
        turn_below: the room (m) under which a hold touches the scene (``turns_deg``). PullTray seed 2's
            grasp kept -0.2 mm (its hand on the chest's top) and OpenBox's -2.3 to 6.3 (BENCHMARKS, "Room
            for the hand"); the policy presses what the demonstrations' hand touched.
    """

    pregrasp_distance: float = 0.10
    approach_speed: float = 0.3
    descend_speed: float = 0.1
    close_s: float = 0.6
    close_margin: float = 0.02
    time_scale: float = 1.0
    follow_speed: float = 0.2
    past_success_s: float = 0.5
    hold_s: float = 0.6
    record_after_success: bool = False
    release_s: float = 0.5
    retreat_distance: float = 0.10
    max_joint_speed: float = MAX_JOINT_SPEED
    max_joint_acceleration: float | None = None
    collision_margin: float = 0.005
    lag_tolerance: float = 0.01
    reach_tolerance: float = 0.015
    rotation_tolerance: float = 0.15
    candidates: int = 4
    home_posture_cost: float = 10.0
    same_hold_cost: float = 5.0
    slipped_hold_cost: float = 100.0
    screen_points: int = 6
    tilt_cost: float = TILT_COST
    place_corrections: int = 2
    slip_replans: int = 2
    place_tolerance: float = PLACE_TOLERANCE
    holds: tuple[str, ...] = ("grasp", "push")
    clearance: float = 0.02
    clearance_cost: float = 0.0
    withdraw_cost: float = 0.0
    turns_deg: tuple[float, ...] = (30.0, -30.0)
    turn_below: float = 0.002

    def __post_init__(self):
        for name in (
            "approach_speed",
            "descend_speed",
            "close_s",
            "time_scale",
            "follow_speed",
            "max_joint_speed",
            "lag_tolerance",
            "reach_tolerance",
            "rotation_tolerance",
            "place_tolerance",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"retarget {name}={getattr(self, name)}: expected a positive number")
        for name in (
            "pregrasp_distance",
            "close_margin",
            "past_success_s",
            "hold_s",
            "release_s",
            "retreat_distance",
            "home_posture_cost",
            "same_hold_cost",
            "slipped_hold_cost",
            "tilt_cost",
            "clearance",
            "clearance_cost",
            "withdraw_cost",
            "turn_below",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"retarget {name}={getattr(self, name)}: expected >= 0")
        if self.max_joint_acceleration is not None and not self.max_joint_acceleration > 0:
            raise ValueError(
                f"retarget max_joint_acceleration={self.max_joint_acceleration}: expected a positive number "
                "or null"
            )
        if not self.holds or set(self.holds) - {"grasp", "push"}:
            raise ValueError(f"retarget holds={self.holds}: expected 'grasp' and/or 'push'")
        for name in ("place_corrections", "slip_replans"):
            if getattr(self, name) < 0:
                raise ValueError(f"retarget {name}={getattr(self, name)}: expected >= 0")
        if self.candidates < 1 or self.screen_points < 1:
            raise ValueError(
                f"retarget candidates={self.candidates}, screen_points={self.screen_points}: expected >= 1"
            )


@dataclass
class HoldRecord:
    """What a dataset's episodes so far did with each ``Candidate.hold``: how many held to a success, and
    how many slipped in their execution check (the episode replanned or not)."""

    held: Counter = field(default_factory=Counter)
    slipped: Counter = field(default_factory=Counter)

    def add(self, hold: tuple, slipped: Sequence[tuple], success: bool, reason: str | None) -> None:
        """One episode planned with ``hold`` after ``slipped`` (``RetargetPlan.slipped``), and its check."""
        self.slipped.update(tuple(h) for h in slipped)
        if success:
            self.held[tuple(hold)] += 1
        elif reason == "grasp slipped":
            self.slipped[tuple(hold)] += 1

    def usual(self) -> tuple | None:
        """The hold most episodes held to a success with (the first of a tie)."""
        return self.held.most_common(1)[0][0] if self.held else None

    def slipping(self) -> set[tuple]:
        """The holds that slipped more often than they held."""
        return {hold for hold, n in self.slipped.items() if n > self.held[hold]}


@dataclass
class Candidate:
    """One way to hold the body, screened along the object path: a detected grasp (as detected or turned by
    pi about its approach axis, and by ``turn_deg`` about its jaw axis), closed on (``grasp``) or, for doors
    and drawers, pushed with closed fingers from in front of the grasp point (``push``)."""

    grasp: int
    flipped: bool
    mode: str
    max_position_error: float
    max_rotation_error: float
    joint_limit_margin: float
    penetration_m: float
    lever_m: float  # horizontal distance of a free body's centre of mass from the grasp (0 otherwise)
    home_distance_rad: float  # summed |joint - home|, averaged over the screened waypoints
    tilt_rad: float  # a free body's grasp approach away from straight down (0 otherwise)
    reachable: bool
    # the open hand's distance at the grasp to the nearest geom not of the held body, up to
    # ``settings.clearance`` (m; None for a free body, or where the screening stopped before the grasp)
    clearance_m: float | None = None
    turn_deg: float = 0.0
    withdraw: float = 0.0  # share of a door's or drawer's grasp-point path out of the fingers (0 otherwise)

    @property
    def hold(self) -> tuple[int, bool, str, float]:
        return self.grasp, self.flipped, self.mode, self.turn_deg

    def cost(self, settings: RetargetSettings, history: HoldRecord | None = None) -> float:
        """mm of IK error, a penalty for ending within 0.25 rad of a joint limit, mm of lever (a parallel
        gripper holds a free body against the torque of its weight by pad friction only), the distance
        from the home posture, a hold other than the usual one of ``history`` or one that slipped there
        more often than it held, the approach's tilt, the clearance short of ``settings.clearance`` and the
        path out of the fingers, weighed by ``settings``."""
        shortfall = 0.0 if self.clearance_m is None else max(0.0, settings.clearance - self.clearance_m)
        usual = history.usual() if history else None
        return (
            1000 * self.max_position_error
            + 40 * max(0.0, 0.25 - self.joint_limit_margin)
            + 1000 * self.lever_m
            + settings.home_posture_cost * self.home_distance_rad
            + settings.same_hold_cost * (usual is not None and self.hold != usual)
            + settings.slipped_hold_cost * (history is not None and self.hold in history.slipping())
            + settings.tilt_cost * self.tilt_rad
            + settings.clearance_cost * 1000 * shortfall
            + settings.withdraw_cost * self.withdraw
        )

    def has_room(self, settings: RetargetSettings, history: HoldRecord | None = None) -> bool:
        """A door's or drawer's open hand keeps all of ``settings.clearance`` at the grasp or, turned, it is
        the usual hold of ``history``: a turned grasp that earned its place keeps it where its room falls a
        few mm short (PullTray seed 2's grip bar, turned -30 degrees: 12-20 mm from episode to episode)."""
        if self.clearance_m is not None and self.clearance_m >= settings.clearance:
            return True
        return bool(self.turn_deg) and history is not None and self.hold == history.usual()

    def worth_turning(self, settings: RetargetSettings) -> bool:
        """As a door's or drawer's best hold, whether its grasps are screened turned too (``turns_deg``): it
        touches the scene (room under ``turn_below``) or, where ``withdraw_cost`` prices it, its path
        pulls out of the fingers."""
        touches = self.clearance_m is not None and self.clearance_m < settings.turn_below
        return touches or (settings.withdraw_cost > 0 and self.withdraw > WITHDRAW_TURN)


def rank(
    candidates: list[Candidate],
    settings: RetargetSettings,
    history: HoldRecord | None = None,
    room_first: bool = False,
) -> list[Candidate]:
    """The reachable ``candidates``, cheapest first; with ``room_first``, those with room for the hand
    (``Candidate.has_room``) that have not slipped more often than they held before the rest."""
    slipping = history.slipping() if history else set()

    def roomy(c: Candidate) -> bool:
        return c.has_room(settings, history) and c.hold not in slipping

    return sorted(
        (c for c in candidates if c.reachable),
        key=lambda c: (room_first and not roomy(c), c.cost(settings, history)),
    )


@dataclass
class RetargetPlan:
    """FR3 actions (N, 8) at the env's control rate and what it took to get them. IK errors are reported at
    the waypoints (steps where a segment's clock advanced); in between, the arm was catching up."""

    actions: np.ndarray  # (N, 8) joint targets (rad) + gripper width (m)
    tcp_targets: np.ndarray  # (N, 3) the TCP target of every step (m)
    position_error: np.ndarray  # (N,) TCP position error after the step's IK (m)
    rotation_error: np.ndarray  # (N,) (rad)
    waypoint: np.ndarray  # (N,) bool: the segment's clock advanced (False: it waited for a lagging arm)
    segments: list[tuple[str, int, int]]  # (name, first step, end step exclusive)
    grasp: int  # index into the trajectory's grasps
    flipped: bool
    mode: str  # "grasp" or "push"
    turn_deg: float  # about the grasp's jaw axis
    proxy_grasp: int
    held_body: str
    tcp_in_body: Pose  # the TCP pose in the held body's frame while holding
    release: bool
    object_target: np.ndarray | None  # (3,) where the proxy left a free held body (m); None for the others
    place_offset: np.ndarray  # (3,) added to the free body's path by its end (m)
    unreachable: list[dict] = field(default_factory=list)  # {step, segment, distance, rotation}
    candidates: list[Candidate] = field(default_factory=list)
    slipped: list[tuple] = field(default_factory=list)  # holds left out: their execution checks slipped

    @property
    def hold(self) -> tuple[int, bool, str, float]:
        """(grasp, flipped, mode, turn_deg): the ``Candidate.hold`` it was planned with."""
        return self.grasp, self.flipped, self.mode, self.turn_deg

    def segment(self, name: str) -> tuple[int, int]:
        for seg, start, end in self.segments:
            if seg == name:
                return start, end
        raise KeyError(f"plan has no segment {name!r}")

    def summary(self) -> dict:
        return {
            "steps": len(self.actions),
            "grasp": self.grasp,
            "flipped": self.flipped,
            "mode": self.mode,
            "turn_deg": self.turn_deg,
            "proxy_grasp": self.proxy_grasp,
            "held_body": self.held_body,
            "release": self.release,
            "place_offset_m": [round(float(v), 4) for v in self.place_offset],
            "segments": {name: [start, end] for name, start, end in self.segments},
            "waited_steps": int(np.count_nonzero(~self.waypoint)),
            "ik_position_error_median_m": float(np.median(self.position_error[self.waypoint])),
            "ik_position_error_p95_m": float(np.percentile(self.position_error[self.waypoint], 95)),
            "ik_position_error_max_m": float(np.max(self.position_error[self.waypoint])),
            "ik_rotation_error_max_rad": float(np.max(self.rotation_error[self.waypoint])),
            "unreachable": self.unreachable,
            "candidates": [asdict(c) for c in self.candidates],
            "slipped": [list(hold) for hold in self.slipped],
        }


class Retargeter:
    """Plans FR3 motion for proxy trajectories of one task, in the scene of ``env`` (an ``Ag2ManipEnv`` of
    the FR3, reset by the caller with the trajectory's seed before ``plan``)."""

    def __init__(self, env: Ag2ManipEnv, settings: RetargetSettings | None = None):
        if env.embodiment.name != "fr3":
            raise ValueError(f"retargeting drives the FR3, not the {env.embodiment.name!r} embodiment")
        self.env, self.settings = env, settings or RetargetSettings()
        self.robot = env.embodiment.robot
        self.ik = ArmIK(env.model, self.robot, self.settings.max_joint_speed, self.settings.collision_margin)
        self.dt = env.control_dt
        self.release = env.task_spec.success.get("type") in RELEASE_PREDICATES
        self.history = HoldRecord()  # of the dataset's episodes so far: set by whoever plans them

    # -- the public entry ----------------------------------------------------------------------------

    def plan(
        self,
        trajectory: ProxyTrajectory,
        place_offset: np.ndarray | None = None,
        slipped: Sequence[tuple] = (),
    ) -> RetargetPlan | None:
        """Plan the FR3's motion for ``trajectory`` (the env must be reset with ``trajectory.seed``); a free
        held body's path is shifted by up to ``place_offset`` (m, world), in proportion along the path. The
        holds in ``slipped`` are left out; None where no other was screened."""
        self._check(trajectory)
        place_offset = np.zeros(3) if place_offset is None else np.asarray(place_offset, dtype=float)
        path = _ObjectPath(self.env, trajectory, self.settings.past_success_s)
        best: RetargetPlan | None = None
        screened: list[Candidate] = []
        # Pushing is the fallback for doors and drawers: screened only when no grasp can be followed.
        modes = ("grasp",) if path.free else self.settings.holds
        for mode in modes:
            candidates = self.screen(trajectory, path, mode, must_reach=mode == modes[-1] and not screened)
            screened += candidates
            for candidate in [c for c in candidates if c.hold not in slipped][: self.settings.candidates]:
                plan = self._plan_with(trajectory, path, candidate, place_offset)
                plan.candidates, plan.slipped = screened, list(slipped)
                if not plan.unreachable:
                    return plan
                if best is None or len(plan.unreachable) < len(best.unreachable):
                    best = plan
        return best

    def screen(
        self, trajectory: ProxyTrajectory, path: _ObjectPath, mode: str = "grasp", must_reach: bool = True
    ) -> list[Candidate]:
        """Every grasp of the held body, both ways round, held in ``mode`` (``grasp`` or ``push``), checked
        at the pre-grasp, the grasp and ``screen_points`` waypoints of the path for IK error and for
        collisions with the scene; the reachable ones, best first. Where the best of a door or drawer is
        worth turning (``Candidate.worth_turning``) or, room unpriced, the dataset's usual hold is a turned
        one, the grasps turned by ``turns_deg`` are screened too. With ``must_reach``, raises when none is
        reachable."""
        s = self.settings
        # free bodies' holds were tuned without the slip memory (``tilt_cost``, the lever): they stay so
        history = HoldRecord(self.history.held) if path.free else self.history
        out = self._screen_turned(trajectory, path, mode, 0.0)
        reachable = rank(out, s, history)
        unpriced = s.clearance_cost == 0  # room decides where the best hold touches, and nowhere else
        usual = history.usual()
        held_turned = unpriced and usual is not None and usual[3] != 0  # the dataset holds it turned
        # unpriced, a dataset keeps the hold it has where it can (one way of doing the task): room decides
        # its first hold, and where that cannot be followed
        keeps_usual = unpriced and any(c.hold == usual for c in reachable)
        worth = not reachable or held_turned or (reachable[0].worth_turning(s) and not keeps_usual)
        if s.turns_deg and not path.free and worth:
            turned = [c for turn in s.turns_deg for c in self._screen_turned(trajectory, path, mode, turn)]
            if unpriced:
                turned = [c for c in turned if c.has_room(s, history)]
            out += turned
            reachable = rank(out, s, history, room_first=unpriced)
        if not reachable and must_reach:
            if not out:
                raise ValueError(
                    f"task {trajectory.task}: no grasp of {path.body_name!r} can be held in mode {mode!r} "
                    f"along the path of trajectory seed {trajectory.seed}"
                )
            nearest = min(out, key=lambda c: c.max_position_error)
            raise ValueError(
                f"task {trajectory.task}: no grasp of {path.body_name!r} is within the FR3's reach without a "
                f"collision along the path of trajectory seed {trajectory.seed} (nearest misses by "
                f"{nearest.max_position_error:.3f} m, presses {nearest.penetration_m:.3f} m into the scene)"
            )
        return reachable

    def _screen_turned(
        self, trajectory: ProxyTrajectory, path: _ObjectPath, mode: str, turn_deg: float
    ) -> list[Candidate]:
        """``screen``'s candidates, reachable or not, of every grasp turned by ``turn_deg``."""
        s, ik = self.settings, self.ik
        out = []
        rows = np.unique(np.linspace(path.first, path.last, s.screen_points).round().astype(int))
        for index, grasp in enumerate(trajectory.grasps):
            if grasp.body != path.body_name:
                continue
            if mode == "push" and path.push_direction(np.asarray(grasp.pos_local)) is None:
                continue  # nothing to push it along
            for flipped in (False, True):
                tcp_in_body = self._tcp_in_body(grasp, flipped, mode, path, turn_deg)
                grasp_pose = path.body_pose(path.first) @ tcp_in_body
                pregrasp = grasp_pose.translated(np.array([0, 0, -s.pregrasp_distance]))
                waypoints = [(path.first, pregrasp, frozenset()), (path.first, grasp_pose, path.geoms)]
                waypoints += [(r, path.body_pose(r) @ tcp_in_body, path.geoms) for r in rows]
                ik.reset(self.env.data.qpos)
                pos = rot = depth = 0.0
                margin = np.inf
                home, clearance = [], None
                for k, (row, target, allowed) in enumerate(waypoints):
                    ik.set_scene_qpos(path.scene_qpos(row))
                    error = ik.solve(target)
                    home.append(float(np.abs(ik.arm_q - HOME_ARM_QPOS).sum()))
                    pos, rot = max(pos, error[0]), max(rot, error[1])
                    depth = max(depth, ik.penetration(allowed))
                    if k == 1 and not path.free:  # the grasp, fingers still open
                        clearance = ik.clearance(path.geoms, s.clearance)
                    margin = min(margin, ik.limit_margin())
                    reachable = (
                        pos <= s.reach_tolerance and rot <= s.rotation_tolerance and depth <= PENETRATION
                    )
                    if not reachable:
                        break  # one missed waypoint rules the candidate out
                lever = path.lever(grasp_pose.pos) if path.free else 0.0
                # the approach axis is the TCP's z; straight down is world -z
                tilt = float(np.arccos(np.clip(-grasp_pose.rot[2, 2], -1.0, 1.0))) if path.free else 0.0
                home_rad = float(np.mean(home))
                withdraw = 0.0 if path.free else path.withdraw(tcp_in_body)
                out.append(
                    Candidate(
                        *(index, flipped, mode, pos, rot, margin, depth, lever, home_rad, tilt, reachable),
                        *(clearance, turn_deg, withdraw),
                    )
                )
        return out

    def _tcp_in_body(
        self, grasp: Grasp, flipped: bool, mode: str, path: _ObjectPath, turn_deg: float = 0.0
    ) -> Pose:
        """The TCP pose in the held body's frame. Pushing puts the closed fingertips against the surface in
        front of the grasp point, along the way the grasp point first moved."""
        pose = Pose.from_quat(grasp.pos_local, grasp.quat_local)
        pose = pose @ _FLIP if flipped else pose
        pose = turned_about_jaw(pose, turn_deg)
        if mode == "push":
            body = path.body_pose(path.first)
            direction = path.push_direction(pose.pos)
            offset = body.rot.T @ (-direction * (grasp.width / 2 + PUSH_CLEARANCE))
            pose = Pose(pose.pos + offset, pose.rot)
        return pose

    # -- internals -----------------------------------------------------------------------------------

    def _check(self, trajectory: ProxyTrajectory) -> None:
        env = self.env
        if trajectory.task != env.task:
            raise ValueError(f"proxy trajectory is of task {trajectory.task!r}: expected {env.task!r}")
        if not (trajectory.phase > 0).any():
            raise ValueError(
                f"proxy trajectory (seed {trajectory.seed}) never reaches an interactable region: "
                "expected an interaction phase to retarget"
            )
        bodies = [env.model.body(name).id for name in trajectory.body_names]
        offset = np.abs(env.data.xpos[bodies] - trajectory.body_pos[0]).max()
        if offset > 2e-3:
            raise ValueError(
                f"the FR3 scene of seed {trajectory.seed} starts {offset:.3f} m from the proxy trajectory's "
                "start state: expected the env reset with the trajectory's seed"
            )

    def _plan_with(
        self, trajectory: ProxyTrajectory, path: _ObjectPath, candidate: Candidate, place_offset: np.ndarray
    ) -> RetargetPlan:
        s, ik, env = self.settings, self.ik, self.env
        grasp = trajectory.grasps[candidate.grasp]
        tcp_in_body = self._tcp_in_body(grasp, candidate.flipped, candidate.mode, path, candidate.turn_deg)
        push = candidate.mode == "push"
        ik.reset(env.data.qpos)
        ik.set_scene_qpos(path.scene_qpos(path.first))
        builder = _PlanBuilder(self, env.agent_pos()[7])
        # Pushing closes the fingers on the way; grasping keeps them open until the grasp pose.
        closed = 0.0 if push else max(0.0, grasp.width - s.close_margin)
        grasp_pose = path.body_pose(path.first) @ tcp_in_body
        pregrasp = grasp_pose.translated(np.array([0.0, 0.0, -s.pregrasp_distance]))
        start = ik.tcp_pose()
        distance, angle = pose_error(start, pregrasp)
        ik.hand_avoids_objects = True
        builder.segment(
            "approach",
            _line(start, pregrasp),
            max(1.0, distance / s.approach_speed, angle),
            width=_ramp(builder.width, closed) if push else None,
        )
        ik.hand_avoids_objects = False
        descend = max(0.5, s.pregrasp_distance / s.descend_speed)
        builder.segment("descend", _line(pregrasp, grasp_pose), descend, smooth=False)
        builder.segment("close", lambda _: grasp_pose, s.close_s, width=_ramp(builder.width, closed))

        offset = place_offset if path.free else np.zeros(3)

        def follow(u: float) -> Pose:
            row = path.first + u * (path.last - path.first)
            # The IK's scene keeps the body on the proxy's path: while holding, the hand may touch objects.
            ik.set_scene_qpos(path.scene_qpos(row))
            body = path.body_pose(row)
            return Pose(body.pos + u * offset, body.rot) @ tcp_in_body

        # The proxy moves things fast (a drawer shut in a third of a second): the arm follows at no more than
        # follow_speed, so the speed cap rarely has to hold the clock back.
        rows = np.arange(path.first, path.last + 1)
        tcp = np.array([(path.body_pose(r) @ tcp_in_body).pos for r in rows])
        length = float(np.linalg.norm(np.diff(tcp, axis=0), axis=1).sum())
        duration = max(
            self.dt,
            s.time_scale * (path.last - path.first) * trajectory.control_dt,
            length / s.follow_speed,
        )
        builder.segment("follow", follow, duration, smooth=False)
        final = follow(1.0)
        builder.segment("hold", lambda _: final, s.hold_s)
        release = self.release or path.released
        if release:
            builder.segment("release", lambda _: final, s.release_s, width=_ramp(closed, GRIPPER_MAX_WIDTH))
            retreat = final.translated(np.array([0.0, 0.0, -s.retreat_distance]))
            builder.segment("retreat", _line(final, retreat), max(0.5, s.retreat_distance / s.descend_speed))
        return builder.finish(
            grasp=candidate.grasp,
            flipped=candidate.flipped,
            mode=candidate.mode,
            turn_deg=candidate.turn_deg,
            proxy_grasp=path.proxy_grasp,
            held_body=path.body_name,
            tcp_in_body=tcp_in_body,
            release=release,
            object_target=path.body_pose(path.last).pos if path.free else None,
            place_offset=offset,
        )


class _PlanBuilder:
    """Runs segments through the IK, one control step each, and collects the plan."""

    def __init__(self, retargeter: Retargeter, width: float):
        self.r, self.width = retargeter, float(width)
        self.start = np.append(retargeter.ik.arm_q, width)  # (8,) where the arm rests before the plan
        self.actions, self.targets, self.errors, self.segments, self.unreachable = [], [], [], [], []
        self.waypoints = []

    def segment(
        self,
        name: str,
        pose_at: Callable[[float], Pose],
        duration: float,
        width: Callable[[float], float] | None = None,
        smooth: bool = True,
    ) -> None:
        r, s = self.r, self.r.settings
        n = max(1, round(duration / r.dt))
        first, waited, step = len(self.actions), 0, 0
        while step < n:
            u = (step + 1) / n
            target = pose_at(min_jerk(u) if smooth else u)
            error = r.ik.step(target, r.dt)
            if width is not None:
                self.width = width(u)
            self._append(target, error)
            # Time scaling: the clock stands still while the arm lags, up to as many extra steps as planned.
            advance = error[0] <= s.lag_tolerance or waited >= n + 20
            self.waypoints.append(advance)
            if advance:
                if error[0] > s.reach_tolerance or error[1] > s.rotation_tolerance:
                    self._unreachable(name, error)
                step += 1
            else:
                waited += 1
        self.segments.append((name, first, len(self.actions)))

    def _append(self, target: Pose, error: tuple[float, float]) -> None:
        self.actions.append(np.append(self.r.ik.arm_q, self.width))
        self.targets.append(target.pos)
        self.errors.append(error)

    def _unreachable(self, name: str, error: tuple[float, float]) -> None:
        self.unreachable.append(
            {
                "step": len(self.actions) - 1,
                "segment": name,
                "distance_m": round(error[0], 4),
                "rotation_rad": round(error[1], 4),
            }
        )

    def finish(self, **fields) -> RetargetPlan:
        actions, errors = np.asarray(self.actions), np.asarray(self.errors)
        step = np.arange(len(actions))  # the planned step that each tick moves toward
        if self.r.settings.max_joint_acceleration is not None:
            path = np.vstack([self.start, actions])  # (N + 1, 8)
            where = retime(path[:, :7], self.r.dt, self.r.settings.max_joint_acceleration)
            actions = sample(path, where)  # the gripper's width keeps its place along the path
            step = np.clip(np.ceil(where - 1e-9).astype(int) - 1, 0, len(self.actions) - 1)

        def tick(planned: int) -> int:  # the first tick toward a planned step
            return int(np.searchsorted(step, planned))

        return RetargetPlan(
            actions=actions.astype(np.float32),
            tcp_targets=np.asarray(self.targets)[step],
            position_error=errors[step, 0],
            rotation_error=errors[step, 1],
            waypoint=np.asarray(self.waypoints, dtype=bool)[step],
            segments=[(name, tick(first), tick(end)) for name, first, end in self.segments],
            unreachable=[u | {"step": tick(u["step"])} for u in self.unreachable],
            **fields,
        )


class _ObjectPath:
    """The held body's recorded path, from the row before the proxy attached to ``past_success_s`` after its
    success row (or the end), or to the last row it held the body where it let go (``released``)."""

    def __init__(self, env: Ag2ManipEnv, trajectory: ProxyTrajectory, past_success_s: float = 0.0):
        attach = int(np.argmax(trajectory.phase > 0))
        self.proxy_grasp = int(trajectory.grasp[attach])
        # The path starts at the state before the attaching step: the constraint that draws the sphere onto
        # the grasp also pulls a light object toward the sphere within that step.
        self.first = max(0, attach - 1)
        self.body_name = trajectory.grasps[self.proxy_grasp].body
        if trajectory.success_step is None:
            self.last = trajectory.steps
        else:
            extra = round(past_success_s / trajectory.control_dt)
            self.last = min(trajectory.steps, int(trajectory.success_step) + extra)
        self.released = trajectory.release_row is not None
        if self.released:
            self.last = min(self.last, trajectory.release_row - 1)
        self.last = max(self.last, self.first)
        index = trajectory.body_names.index(self.body_name)
        self.pos, self.quat = trajectory.body_pos[:, index], trajectory.body_quat[:, index]
        self.qpos = trajectory.joint_qpos
        m = env.model
        body = m.body(self.body_name).id
        self.free = m.body_jntadr[body] >= 0 and m.jnt_type[m.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_FREE
        self.geoms = frozenset(np.flatnonzero(m.geom_bodyid == body).tolist())
        self.com_local = m.body_ipos[body].copy()
        self._columns = []  # (scene qpos address, trajectory column, width)
        column = 0
        for name, width in zip(trajectory.joint_names, trajectory.joint_qpos_width, strict=True):
            self._columns.append((int(m.joint(name).qposadr[0]), column, width))
            column += width

    def _blend(self, row: float) -> tuple[int, int, float]:
        low = int(np.floor(row))
        high = min(low + 1, len(self.pos) - 1)
        return low, high, row - low

    def lever(self, point: np.ndarray) -> float:
        """Horizontal distance (m) from a world point to the body's centre of mass, at the first row."""
        body = self.body_pose(self.first)
        return float(np.linalg.norm((body.pos + body.rot @ self.com_local - point)[:2]))

    def withdraw(self, tcp_in_body: Pose) -> float:
        """The share (0-1) of the TCP's path, held at ``tcp_in_body``, that runs against its approach axis
        (out of the fingers)."""
        poses = [self.body_pose(row) @ tcp_in_body for row in range(self.first, self.last + 1)]
        steps = np.diff([p.pos for p in poses], axis=0)  # (N - 1, 3)
        approach = np.array([p.rot[:, 2] for p in poses[:-1]])
        length = np.linalg.norm(steps, axis=1).sum()
        out = np.clip(-(steps * approach).sum(axis=1), 0.0, None).sum()
        return float(out / length) if length > 0 else 0.0

    def push_direction(self, point_local: np.ndarray) -> np.ndarray | None:
        """Unit world direction in which ``point_local`` (held body frame) first moved by 1 cm or more; None
        where it never did (a point near a hinge)."""
        start = self.body_pose(self.first)
        p0 = start.pos + start.rot @ point_local
        for row in range(self.first + 1, self.last + 1):
            pose = self.body_pose(row)
            moved = pose.pos + pose.rot @ point_local - p0
            if np.linalg.norm(moved) >= 0.01:
                return moved / np.linalg.norm(moved)
        return None

    def body_pose(self, row: float) -> Pose:
        low, high, f = self._blend(row)
        a, b = Pose.from_quat(self.pos[low], self.quat[low]), Pose.from_quat(self.pos[high], self.quat[high])
        return interpolate_pose(a, b, f)

    def scene_qpos(self, row: float) -> dict[int, np.ndarray]:
        low, high, f = self._blend(row)
        q = (1 - f) * self.qpos[low] + f * self.qpos[high]
        out = {}
        for adr, column, width in self._columns:
            value = q[column : column + width].copy()
            if width == 7:  # a free joint: keep its quaternion unit length
                value[3:] /= np.linalg.norm(value[3:])
            out[adr] = value
        return out


def turned_about_jaw(tcp: Pose, turn_deg: float) -> Pose:
    """A TCP pose turned about its jaw axis (its y) through itself: the fingers close on the same two
    contacts, approached from another side."""
    return tcp @ Pose.from_quat(np.zeros(3), axis_angle_quat([0.0, 1.0, 0.0], np.radians(turn_deg)))


def _line(a: Pose, b: Pose) -> Callable[[float], Pose]:
    return lambda u: interpolate_pose(a, b, u)


def _ramp(a: float, b: float) -> Callable[[float], float]:
    return lambda u: a + min_jerk(u) * (b - a)
