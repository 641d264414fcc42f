"""The live simulated world: a table, two Pandas, the task's objects, physics at 240 Hz.

``World(scene)`` builds everything from a :class:`gfc.sim.scene.SceneSpec` in a headless DIRECT
client, plus a :class:`gfc.sim.planning.PlanningScene` (kinematic copy for IK and collision).

Arms are position-controlled along planned joint paths; the fingers are position-controlled with
a gear constraint (ratio -1) that couples them, as the URDF's mimic tag is ignored by pybullet.
Grasps close by friction. How a grasp then holds is the world's ``hold``: ``"friction"``, the
pads' friction alone, or ``"firm"``, where a grasp that friction has verified (both fingers on
the object, and it came up with the hand or stayed in the receiving hand) is then held by a
fixed constraint of bounded force (:meth:`World.secure`) until the fingers open.

Physics trouble — a blow-up (non-finite state, objects flying off), a step budget exceeded, a
pybullet error — raises :class:`SimulationFailure`, which every skill executor turns into a
Type 3 outcome.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim import HOLDS
from gfc.sim.arm import (
    ARM_JOINTS,
    EE_LINK,
    FINGER_JOINTS,
    FINGER_OPEN,
    GRIPPER_LINKS,
    HOME_Q,
    IK_RESTARTS,
    MAX_TORQUE,
    MAX_VEL,
)
from gfc.sim.motion import PlanResult, densify, plan_joint_path
from gfc.sim.objects import KINDS, create_body
from gfc.sim.planning import Carry, PlanningScene, Query, allow, create_table, load_panda
from gfc.sim.scene import SceneSpec

DT = 1.0 / 240.0
GRIP_FORCE = 70.0  # N per finger: the Panda hand's continuous force rating
#: the firm hold's force bound (N, also N m): the two pads' friction capacity, 2 x 1.5 x 70 N
FIRM_HOLD_FORCE = 2 * 1.5 * GRIP_FORCE
VEL_FRACTION = 0.5  # execute at this fraction of the Panda's joint speed limits
HOLDING_VEL_FRACTION = 0.25  # ... and at this fraction while the arm holds an object


class SimulationFailure(RuntimeError):
    """Physics went wrong (blow-up, step budget, pybullet error): a Type 3 outcome."""


@dataclass
class Held:
    obj: str
    X_EO: Array  # measured right after the grasp closed
    constraint: int | None = None  # the firm hold's constraint (World.secure), while it holds
    #: the hand closed half a turn about its approach axis from the commanded grasp (the
    #: fingers swapped: the same grasp, see gfc.skills.motion.symmetric_grasp); the hand
    #: targets of a plan made for the commanded grasp turn with it (motion.hand_target)
    flipped: bool = False


@dataclass
class StepBudget:
    max_steps: int = 20000
    used: int = 0


@dataclass
class Recorder:
    every: int = 8
    frames: list[np.ndarray] = field(default_factory=list)
    width: int = 320
    height: int = 240


class World:
    def __init__(self, scene: SceneSpec, seed: int = 0, hold: str = "friction") -> None:
        if hold not in HOLDS:
            raise ValueError(f"unknown hold {hold!r}: expected one of {', '.join(HOLDS)}")
        self.hold = hold
        self.scene = scene
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(DT, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=80, physicsClientId=c)
        self.table = create_table(c)
        self.arms: dict[str, int] = {}
        self.X_WB: dict[str, Array] = {}
        for arm, X_WB in scene.arm_bases.items():
            body = load_panda(c, X_WB, self_collision=False)
            self.arms[arm] = body
            self.X_WB[arm] = np.asarray(X_WB, dtype=float)
            for j, v in zip(ARM_JOINTS, HOME_Q, strict=True):
                pb.resetJointState(body, j, float(v), physicsClientId=c)
            for j in FINGER_JOINTS:
                pb.resetJointState(body, j, FINGER_OPEN, physicsClientId=c)
                pb.changeDynamics(body, j, lateralFriction=1.5, spinningFriction=0.01,
                                  physicsClientId=c)
            gear = pb.createConstraint(body, FINGER_JOINTS[0], body, FINGER_JOINTS[1],
                                       pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
                                       physicsClientId=c)
            pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=c)
        self.objects: dict[str, int] = {}
        self.kinds: dict[str, str] = {}
        for o in scene.objects:
            self.objects[o.name] = create_body(c, KINDS[o.kind], o.X_WO, static=o.static)
            self.kinds[o.name] = o.kind
        self.names = {b: n for n, b in self.objects.items()}
        self.names.update({b: n for n, b in self.arms.items()})
        self.names[self.table] = "table"
        self.targets: dict[str, Array] = {a: HOME_Q.copy() for a in self.arms}
        self.target_vel: dict[str, Array] = {a: np.zeros(7) for a in self.arms}
        self.max_tracking_error = 0.0
        self.finger_targets: dict[str, float] = {a: FINGER_OPEN for a in self.arms}
        self.held: dict[str, Held | None] = {a: None for a in self.arms}
        self.planning = PlanningScene(scene)
        self.budget = StepBudget()
        self.recorder: Recorder | None = None
        self.events: list[dict] = []
        self._apply_motors()
        self.settle(60)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        for cid in (self.client,):
            try:
                pb.disconnect(cid)
            except pb.error:
                pass
        self.planning.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    def object_pose(self, name: str) -> Array:
        """X_WO (the object frame is its COM frame, see gfc.sim.objects)."""
        pos, quat = pb.getBasePositionAndOrientation(self.objects[name],
                                                     physicsClientId=self.client)
        return gm.from_pybullet(pos, quat)

    def object_poses(self) -> dict[str, Array]:
        return {n: self.object_pose(n) for n in self.objects}

    def arm_q(self, arm: str) -> Array:
        states = pb.getJointStates(self.arms[arm], ARM_JOINTS, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def finger_width(self, arm: str) -> float:
        states = pb.getJointStates(self.arms[arm], FINGER_JOINTS, physicsClientId=self.client)
        return float(states[0][0] + states[1][0])

    def ee_pose(self, arm: str) -> Array:
        """X_WE of an arm's grasp frame (panda_grasptarget)."""
        ls = pb.getLinkState(self.arms[arm], EE_LINK, computeForwardKinematics=True,
                             physicsClientId=self.client)
        return gm.from_pybullet(ls[4], ls[5])

    def X_BE(self, arm: str) -> Array:
        return gm.inverse(self.X_WB[arm]) @ self.ee_pose(arm)

    def holder_of(self, obj: str) -> list[str]:
        return [a for a, h in self.held.items() if h is not None and h.obj == obj]

    def other(self, arm: str) -> str:
        return next(a for a in self.arms if a != arm)

    # ------------------------------------------------------------------ physics
    def _apply_motors(self) -> None:
        for arm, body in self.arms.items():
            pb.setJointMotorControlArray(
                body, ARM_JOINTS, pb.POSITION_CONTROL, targetPositions=self.targets[arm].tolist(),
                targetVelocities=self.target_vel[arm].tolist(), forces=MAX_TORQUE.tolist(),
                positionGains=[0.3] * 7, velocityGains=[1.0] * 7,
                physicsClientId=self.client)
            w = self.finger_targets[arm]
            pb.setJointMotorControlArray(
                body, FINGER_JOINTS, pb.POSITION_CONTROL, targetPositions=[w, w],
                forces=[GRIP_FORCE, GRIP_FORCE], positionGains=[0.05, 0.05],
                physicsClientId=self.client)

    def step(self, n: int = 1) -> None:
        """Advance physics n steps, checking for blow-ups; raises SimulationFailure."""
        for i in range(n):
            self.budget.used += 1
            if self.budget.used > self.budget.max_steps:
                raise SimulationFailure(f"step budget of {self.budget.max_steps} exceeded")
            try:
                pb.stepSimulation(physicsClientId=self.client)
            except pb.error as exc:
                raise SimulationFailure(f"pybullet error: {exc}") from exc
            if self.recorder is not None and self.budget.used % self.recorder.every == 0:
                from gfc.sim.render import render_rgb

                self.recorder.frames.append(render_rgb(self, self.recorder.width,
                                                       self.recorder.height))
            if i % 20 == 19:
                self.check_sane()

    def check_sane(self) -> None:
        for name, body in self.objects.items():
            pos, _ = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
            lin, ang = pb.getBaseVelocity(body, physicsClientId=self.client)
            if not np.all(np.isfinite(pos)) or np.linalg.norm(lin) > 8.0 \
                    or np.linalg.norm(ang) > 80.0:
                raise SimulationFailure(f"physics blow-up: {name} v={np.linalg.norm(lin):.1f}")

    def settle(self, n: int = 120) -> None:
        self.step(n)

    def settle_until_still(self, max_steps: int = 480, tol: float = 0.01) -> None:
        for _ in range(max_steps // 20):
            self.step(20)
            v = max(np.linalg.norm(pb.getBaseVelocity(b, physicsClientId=self.client)[0])
                    for b in self.objects.values())
            if v < tol:
                return

    # ------------------------------------------------------------------ planning scene
    def sync_planning(self) -> PlanningScene:
        # a hand that holds something is checked at its opening, closed on what it holds; an
        # empty hand open, as it approaches its next grasp
        fingers = {a: self.finger_width(a) / 2 if self.held[a] is not None else FINGER_OPEN
                   for a in self.arms}
        self.planning.sync({a: self.arm_q(a) for a in self.arms}, self.object_poses(), fingers)
        return self.planning

    def query(self, arms: tuple[str, ...], extra_allow: tuple = (), margin: float = 0.0) -> Query:
        carry = {a: Carry(h.obj, h.X_EO) for a, h in self.held.items()
                 if h is not None and a in arms}
        return Query(arms, carry, allow(*extra_allow), margin)

    def ik(self, arm: str, X_WE: Array, query: Query | None = None,
           q_seed: Array | None = None, restarts: int = IK_RESTARTS) -> Array | None:
        """IK on the kinematic copy; with a query, only collision-free solutions count."""
        ps = self.planning
        kin = ps.arms[arm]
        accept: Callable[[Array], bool] | None = None
        if query is not None:
            def accept(q: Array) -> bool:
                return ps.free({arm: q}, query)
        q = kin.ik(X_WE, self.arm_q(arm) if q_seed is None else q_seed, self.rng,
                   restarts=restarts, accept=accept)
        return q

    def plan(self, arm: str, q_goal: Array, query: Query, timeout: float = 3.0) -> PlanResult:
        return plan_joint_path(self.planning, arm, self.arm_q(arm), q_goal, query,
                               timeout=timeout, seed=int(self.rng.integers(1 << 30)))

    def cartesian_path(self, arm: str, X_WE_goal: Array, query: Query | None,
                       step: float = 0.01, q_start: Array | None = None,
                       X_WE_start: Array | None = None) -> tuple[list[Array] | None, str]:
        """Joint waypoints following a straight line (position) / geodesic (rotation) of E.

        Each waypoint's IK is seeded by the previous one and must stay close to it (no
        branch jumps); with a query, every waypoint is collision-checked.
        """
        kin = self.planning.arms[arm]
        q = self.arm_q(arm) if q_start is None else q_start
        X0 = kin.fk(q) if X_WE_start is None else X_WE_start
        dp, dr = gm.pose_distance(X0, X_WE_goal)
        n = max(1, int(np.ceil(max(dp / step, dr / 0.05))))
        path = [q]
        for t in np.linspace(0, 1, n + 1)[1:]:
            X = gm.interpolate(X0, X_WE_goal, float(t))
            q_new = kin.ik(X, q, self.rng, restarts=0, refine=6, use_home=False)
            if q_new is None:
                return None, "no IK along the straight-line motion"
            if np.max(np.abs(q_new - q)) > 0.35:
                return None, "IK branch jump along the straight-line motion"
            if query is not None and not self.planning.free({arm: q_new}, query):
                c = self.planning.contacts({arm: q_new}, query)
                return None, f"straight-line motion blocked ({c[0].a} vs {c[0].b})"
            path.append(q_new)
            q = q_new
        return path, ""

    # ------------------------------------------------------------------ execution
    def execute_path(self, paths: dict[str, list[Array]], settle_steps: int = 200,
                     speed: float = VEL_FRACTION,
                     watch: tuple[tuple[str, str], ...] = ()) -> set[tuple[str, str]]:
        """Track joint paths (one per arm, executed simultaneously) with position control.

        Returns the ``watch`` pairs (names) that touched at any step of the execution.
        """
        touched: set[tuple[str, str]] = set()
        dense = {a: densify(p, MAX_VEL * speed * DT) for a, p in paths.items()}
        n = max(len(p) for p in dense.values())
        for k in range(n):
            for a, p in dense.items():
                i = min(k, len(p) - 1)
                self.targets[a] = p[i]
                self.target_vel[a] = (p[i + 1] - p[i]) / DT if i + 1 < len(p) else np.zeros(7)
            self._apply_motors()
            self.step(1)
            for pair in watch:
                if pair not in touched and self.touching(*pair):
                    touched.add(pair)
            if k % 10 == 0:
                err = max(float(np.max(np.abs(self.arm_q(a) - self.targets[a]))) for a in dense)
                self.max_tracking_error = max(self.max_tracking_error, err)
        for a in dense:
            self.target_vel[a] = np.zeros(7)
        self._apply_motors()
        for _ in range(settle_steps // 10):
            err = max(np.max(np.abs(self.arm_q(a) - self.targets[a])) for a in paths)
            if err < 2e-3:
                break
            self.step(10)
            for pair in watch:
                if pair not in touched and self.touching(*pair):
                    touched.add(pair)
        return touched

    def set_gripper(self, arm: str, width_each: float, steps: int = 120) -> None:
        h = self.held[arm]
        if h is not None and h.constraint is not None and 2 * width_each > self.finger_width(arm):
            self.detach(h.constraint)   # opening lets go of a firm hold
            h.constraint = None
        self.finger_targets[arm] = width_each
        self._apply_motors()
        last = self.finger_width(arm)
        for _ in range(steps // 10):
            self.step(10)
            w = self.finger_width(arm)
            if abs(w - last) < 2e-4 and abs(w - 2 * width_each) < 0.078:
                break
            last = w
        self.step(10)

    def finger_contacts(self, arm: str, obj: str) -> tuple[bool, bool]:
        pts = pb.getContactPoints(self.arms[arm], self.objects[obj],
                                  physicsClientId=self.client)
        links = {cp[3] for cp in pts}
        return FINGER_JOINTS[0] in links, FINGER_JOINTS[1] in links

    def touching(self, a: str, b: str) -> bool:
        ba = self.arms.get(a, self.objects.get(a, self.table if a == "table" else -1))
        bb = self.arms.get(b, self.objects.get(b, self.table if b == "table" else -1))
        return bool(pb.getContactPoints(ba, bb, physicsClientId=self.client))

    def grip_check(self, arm: str, tol_pos: float = 0.02, tol_rot: float = 0.25) -> str:
        """'' if the arm still holds its object as grasped, else the reason."""
        h = self.held[arm]
        if h is None:
            return "nothing held"
        X_EO = gm.inverse(self.ee_pose(arm)) @ self.object_pose(h.obj)
        dp, dr = gm.pose_distance(X_EO, h.X_EO)
        axis = KINDS[self.kinds[h.obj]].symmetry_axis
        if axis is not None:   # a turn about the axis is no slip: only the axis's tilt counts
            a = np.asarray(axis, dtype=float)
            dr = float(np.arccos(np.clip((X_EO[:3, :3] @ a) @ (h.X_EO[:3, :3] @ a), -1.0, 1.0)))
        if dp > tol_pos or dr > tol_rot:
            tilt = " of its axis" if axis is not None else ""
            return f"{h.obj} slipped in the {arm} gripper ({dp * 100:.1f} cm, {dr:.2f} rad{tilt})"
        left, right = self.finger_contacts(arm, h.obj)
        if not (left and right):
            return f"{h.obj} lost contact with the {arm} fingers"
        return ""

    def secure(self, arm: str) -> None:
        """Under the firm hold, fix the arm's held object to the hand where it sits now (a
        grasp friction has verified); under the friction hold, nothing. The constraint's
        force is bounded (FIRM_HOLD_FORCE): a collision or a blow stronger than the pads'
        friction still moves the object, and the grip check still measures it."""
        h = self.held[arm]
        if self.hold == "firm" and h is not None and h.constraint is None:
            h.constraint = self.attach(arm, h.obj, FIRM_HOLD_FORCE)

    def drop(self, arm: str) -> None:
        """The arm holds nothing any more (its firm hold, if any, removed)."""
        h = self.held[arm]
        if h is not None and h.constraint is not None:
            self.detach(h.constraint)
        self.held[arm] = None

    def attach(self, arm: str, obj: str, max_force: float) -> int:
        """A fixed constraint between the hand and an object at their current relative pose,
        of bounded force."""
        X_WO = self.object_pose(obj)
        ls = pb.getLinkState(self.arms[arm], EE_LINK, physicsClientId=self.client)
        # constraint frames are in the link's COM frame and the object's COM (= O) frame
        X_W_Ecom = gm.from_pybullet(ls[0], ls[1])
        X_Ecom_O = gm.inverse(X_W_Ecom) @ X_WO
        p, q = gm.to_pybullet(X_Ecom_O)
        cid = pb.createConstraint(self.arms[arm], EE_LINK, self.objects[obj], -1,
                                  pb.JOINT_FIXED, [0, 0, 0], p, [0, 0, 0], q, [0, 0, 0, 1],
                                  physicsClientId=self.client)
        pb.changeConstraint(cid, maxForce=max_force, physicsClientId=self.client)
        return cid

    def detach(self, cid: int) -> None:
        pb.removeConstraint(cid, physicsClientId=self.client)

    def gripper_links(self) -> frozenset[int]:
        return GRIPPER_LINKS

    def wall_clock(self) -> float:
        return time.perf_counter()
