"""Whole-body differential IK over the torso (4 joints) and both arms (6 + 6), one QP per tick (placo).

Each tick solves for the joint step Δq that minimises, in the least-squares sense,

    Σ_hands  w_p·|p_target − p(q + Δq)|² + w_o·|log(R(q + Δq)ᵀ·R_target)|²        (hand pose tasks)
    + w_t·|q_torso + Δq_torso − q_torso,ref|² + w_a·|q_arm + Δq_arm − q_arm,ref|²   (posture preferences)
    + w_m·|Δq_torso|²                                                            (torso motion cost)
    + w_c·|Δq − v₀·dt|²                                                          (continuity)
    + w_r·|Δq|²                                                                  (regularisation)

subject to the operational joint position limits, narrowed for each step to what a jerk-limited stop can still
keep (``Δq ≤ v_brake(upper − q)·dt``, :func:`~r1_wbc.control.tracking.braking_speed`), |Δq| ≤ v_max·dt, and, for
every listed pair of collision
primitives, ``d(q) + J_d·Δq ≥ margin``, and for every torso and arm joint the static load to first order
``|g_i(q) + ∂g_i/∂q·Δq| ≤ share·τ_max,i`` (:meth:`WholeBodyIK._bound_static_loads`; hard constraints), then
integrates ``q ← q + Δq``. Frames are
``base_link``'s: the floating base of placo's model is masked, and so are the steering, wheel and finger joints.

**Where a constraint blocks a hand.** Two things made the QP flip between two solutions from one step to the next
while a hand pressed against a collision margin (tests/test_stops.py: the torso's velocity change reversed 376 times
in 4 s, the arm's 956):

- placo linearises each pair at coal's witness points, and a gripper cylinder lying parallel to a face has a
  segment of closest points, so the witness point jumped between its ends. The grippers are therefore a row of
  balls in the IK's model (:func:`sphere_chained_urdf`; one witness point per ball): torso reversals 376 → 3.
- With the hand held at the margin, the rest of its error leaves the QP a nearly flat choice (the wrist at its
  slowed speed limit), and the deadbeat step went to +v_max one step and −v_max the next. The continuity cost
  ``w_c`` (``ik.continuity_weight``), with ``v₀`` each group's velocity over the last step, makes the QP keep its
  last motion where nothing else decides: arm reversals 366 → 5.

**The base in the QP.** Placo's model has a planar base in front of ``base_link`` (:func:`planar_base_urdf`: prismatic
x, prismatic y, revolute yaw from ``odom``), masked unless :meth:`WholeBodyIK.set_base_free`. The IK's world is
``base_link`` where it stands at the tick's start (:meth:`WholeBodyIK.rebase` puts the base joints back to zero), so
with the base masked nothing differs from a fixed base. With it free, the QP also finds the base's step
``(Δx, Δy, Δψ)`` (in that frame), at most the configured hand-driven base speeds times ``dt``, costed
``w_b·|Δbase|²`` (``ik.base_motion_weight``), and a hand whose target is in odom keeps within
:data:`REACH_RADIUS` of where the ready pose has it in base_link, softly (``ik.reach_weight``, a relative position
task whose target is the nearest point of that sphere: zero cost inside it). So the arms and torso take small
corrections and the base large ones, until the hand is back within that reach;
targets in ``base_link`` are then tracked relative to it (they move with the base), targets in ``odom`` in the IK's
world (the caller expresses them there from its odometry), and the balance task is off: placo's centre-of-mass task
is in the world, and the QP served it by rolling the base back under an arm reaching forward (with the base's last
step added to its target, the base ran backwards at full speed while the arm stretched to hold its target; the static
torque guard still refuses steps into poses the torso cannot hold).

The torso joins in through the same least squares. Its motion costs more than the arms' (``w_m``): it carries
the whole upper body, whose dynamic loads its 100 Nm motors must bear, and it moves a hand a long way per radian.
So the arms do what they can, and a hand target below or far in front of the shoulders is reached by bending the
torso. A hand target is tracked in base_link, or relative to torso_link4 (the vendor's convention: it stays in the
torso frame while the torso moves). A hand without a target keeps its last pose in base_link (so that a moving
torso does not drag it along); a group driven from elsewhere (free-drive, a joint move) is masked and its joints
are set from outside each tick.
"""

from __future__ import annotations

import re
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
import placo

from r1_wbc.control.self_collision import cylinder_cover
from r1_wbc.control.tracking import braking_distance, braking_distance_slope, braking_speed
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import (ARMS, BASE_FRAME, GRIPPER_FRAMES, GROUP_JOINTS, MOTOR_GROUPS, ODOM_FRAME, REPO_ROOT,
                                TORSO_FRAME, RobotModel)

MASKED_GROUPS = ("steering", "wheels", "left_gripper", "right_gripper")
REACHED_POSITION = 2e-3      # m: a hand this close to its target counts as there
REACHED_ORIENTATION = np.radians(1.0)
AT_LIMIT = 1e-3              # rad: a joint this close to a limit counts as at it
AT_TORQUE_SHARE = 0.01       # share of its static-load bound within which a joint's load counts as at it
APPROACH_FLOOR = 0.05        # share of the velocity limits left at the collision margin
COLLISION_NEAR = 5e-3        # m beyond the margin within which a pair counts as what stops a hand
RECOVERY_SPEED = 0.02        # m/s at which a pair found closer than the margin is moved out to it
BASE_JOINTS = ("base_x", "base_y", "base_yaw")  # the planar base in placo's model: odom -> base_link
BASE_RANGE = 1e3             # m and rad: the base joints' range (none in practice)
REACH_RADIUS = 0.15          # m around its ready-pose place in base_link within which a hand costs the base nothing
SPHERE_CHAINED_LINKS = ("left_gripper_link", "right_gripper_link")  # a row of balls in the IK's collision model


def planar_base_urdf(urdf_path: Path) -> str:
    """The text of the URDF at ``urdf_path`` with a planar base in front of its root ``base_link``: ``odom`` →
    prismatic ``base_x`` → prismatic ``base_y`` → revolute ``base_yaw`` → ``base_link`` (massless links)."""
    text = urdf_path.read_text()
    links = "".join(f'  <link name="{name}"/>\n' for name in (ODOM_FRAME, "base_x_link", "base_y_link"))
    chain = ((ODOM_FRAME, "base_x_link", "prismatic", "1 0 0"), ("base_x_link", "base_y_link", "prismatic", "0 1 0"),
             ("base_y_link", BASE_FRAME, "revolute", "0 0 1"))
    joints = "".join(f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                     f'<axis xyz="{axis}"/><limit lower="{-BASE_RANGE}" upper="{BASE_RANGE}" velocity="1" '
                     f'effort="1"/></joint>\n' for name, (parent, child, kind, axis) in zip(BASE_JOINTS, chain))
    start = text.index("<link ")
    # The wheels (masked in the IK) as revolute joints whose bounds are never reached: a continuous joint has two
    # configuration coordinates (cos, sin), and placo's joint-space half-spaces take one per joint after the
    # free-flyer (the static-load rows)
    body = re.sub(r'type="continuous">(.*?)</joint>',
                  rf'type="revolute">\1  <limit lower="{-BASE_RANGE}" upper="{BASE_RANGE}" velocity="1" effort="1"/>\n'
                  r'  </joint>', text[start:], flags=re.S)
    return text[:start] + links + joints + "  " + body


def sphere_chained_urdf(text: str, links: tuple[str, ...]) -> str:
    """The URDF ``text`` with each collision cylinder of ``links`` (radius ``r``, half length ``h``) replaced by a row
    of balls that covers it (:func:`~r1_wbc.control.self_collision.cylinder_cover`, as the goal solver's clearances
    do): up to 0.12·r proud of the side, 0.62·r beyond each flat end. A ball has one closest point to any convex
    solid, where a cylinder parallel to a face has a segment of them."""
    start = text.index("<robot")
    root = ET.fromstring(text[start:])
    for link in root.iter("link"):
        if link.get("name") not in links:
            continue
        for collision in link.findall("collision"):
            cylinder = collision.find("geometry/cylinder")
            if cylinder is None:
                continue
            origin = collision.find("origin")
            centre = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
            axis = pin.rpy.rpyToMatrix(*(float(v) for v in origin.get("rpy", "0 0 0").split()))[:, 2]
            offsets, ball_radius = cylinder_cover(float(cylinder.get("radius")), float(cylinder.get("length")) / 2.0)
            link.remove(collision)
            for offset in offsets:
                ball = ET.SubElement(link, "collision")
                ET.SubElement(ball, "origin", xyz=" ".join(f"{v:.9g}" for v in centre + offset * axis), rpy="0 0 0")
                ET.SubElement(ET.SubElement(ball, "geometry"), "sphere", radius=f"{ball_radius:.9g}")
    return text[:start] + ET.tostring(root, encoding="unicode") + "\n"


@dataclass
class HandStatus:
    """How far a hand's IK pose is from its (smoothed) target, and why, when it is not there."""

    position_error: float = 0.0      # m
    orientation_error: float = 0.0   # rad (0 for position-only targets)
    reason: str = ""                 # "", "out of reach", "joint limit: ...", "self-collision: ..."


@dataclass
class IKStatus:
    hands: dict[str, HandStatus] = field(default_factory=dict)
    min_distance: float = float("inf")   # m, over the checked collision pairs
    closest_pair: str = ""
    solve_time: float = 0.0              # s, of the last step


class WholeBodyIK:
    """Placo QP IK for torso and arms. :meth:`reset` it from the measured pose, then :meth:`step` each tick."""

    def __init__(self, robot: RobotModel, config: R1Config, dt: float) -> None:
        ik = config.ik
        self.config = config
        # Built without collision pairs, then given ours: placo warns at construction of the listed pairs in contact
        # in the all-zero configuration, where the gripper's balls overhang link 2 (a pose the robot never takes)
        self.robot = placo.RobotWrapper(str(robot.urdf_path.parent), placo.Flags.ignore_collisions,
                                        sphere_chained_urdf(planar_base_urdf(robot.urdf_path), SPHERE_CHAINED_LINKS))
        pairs = Path(ik.collision_pairs)
        self.collision_pairs = pairs if pairs.is_absolute() else REPO_ROOT / pairs  # the pairs kept apart
        self.robot.load_collision_pairs(str(self.collision_pairs))
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.dt = dt
        for group in MASKED_GROUPS:
            for joint in GROUP_JOINTS[group]:
                self.solver.mask_dof(joint)
        chassis = config.chassis
        for joint, speed in zip(BASE_JOINTS, (chassis.hands_linear_speed, chassis.hands_linear_speed,
                                              chassis.hands_angular_speed)):
            self.solver.mask_dof(joint)
            self.robot.set_joint_limits(joint, -BASE_RANGE, BASE_RANGE)
            self.robot.set_velocity_limit(joint, speed)
        self.base_free = False
        for group in MOTOR_GROUPS:
            limits = config.group(group)
            for i, joint in enumerate(GROUP_JOINTS[group]):
                self.robot.set_joint_limits(joint, limits.position_lower[i], limits.position_upper[i])
                self.robot.set_velocity_limit(joint, limits.velocity[i])
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)

        # Each hand has three tasks, one active at a time: its pose in the IK's world (base_link, or odom targets
        # expressed there), its pose relative to base_link (while the base is free: a base_link target moves with
        # it), and its pose relative to torso_link4 (a target in the torso frame stays there while the torso moves:
        # the vendor's convention).
        self.hand_tasks = {}
        self.base_hand_tasks = {}
        self.torso_hand_tasks = {}
        for arm in ARMS:
            task = self.solver.add_frame_task(GRIPPER_FRAMES[arm], np.eye(4))
            task.configure(arm, "soft", ik.position_weight, ik.orientation_weight)
            self.hand_tasks[arm] = task
            for reference, tasks, name in ((BASE_FRAME, self.base_hand_tasks, f"{arm}_in_base"),
                                           (TORSO_FRAME, self.torso_hand_tasks, f"{arm}_in_torso")):
                relative = self.solver.add_relative_frame_task(reference, GRIPPER_FRAMES[arm], np.eye(4))
                relative.configure(name, "soft", 0.0, 0.0)
                tasks[arm] = relative
        # Posture preferences: the ready pose (elbows bent, away from the stretched-arm singularity).
        for group in MOTOR_GROUPS:
            task = self.solver.add_joints_task()
            task.set_joints(dict(zip(GROUP_JOINTS[group], config.ready_pose[group])))
            weight = ik.torso_posture_weight if group == "torso" else ik.arm_posture_weight
            task.configure(f"posture_{group}", "soft", weight)
        # Balance: the robot's centre of mass kept at its ready-pose place in x (forward), so that the torso
        # lowers the chest by folding rather than tipping forward, which its pitch motors could not carry.
        self.balance = self.solver.add_com_task(np.zeros(3))
        self.balance.mask.set_axises("x")
        self.balance.configure("balance", "soft", ik.balance_weight)
        self.base_motion = self.solver.add_joints_task()
        self.base_motion.set_joints({joint: 0.0 for joint in BASE_JOINTS})
        self.base_motion.configure("base_motion", "soft", 0.0)
        self.reach_tasks = {arm: self.solver.add_relative_position_task(BASE_FRAME, GRIPPER_FRAMES[arm], np.zeros(3))
                            for arm in ARMS}
        for arm, task in self.reach_tasks.items():
            task.configure(f"{arm}_reach", "soft", 0.0)
        self._comfort: dict[str, np.ndarray] = {}  # m, base_link: each hand's place at the ready pose
        self._set_posture_reference(config)
        self.torso_motion = self.solver.add_joints_task()
        self.torso_motion.configure("torso_motion", "soft", ik.torso_motion_weight)
        self.continuity = self.solver.add_joints_task()  # targets: where the last step's velocity would take each joint
        self.continuity.configure("continuity", "soft", ik.continuity_weight)
        self.solver.add_regularization_task(ik.regularization)
        if ik.self_collisions:
            self.collisions = self.solver.add_avoid_self_collisions_constraint()
            self.collisions.configure("self_collisions", "hard", 1.0)
            self.collisions.self_collisions_margin = ik.collision_margin
            self.collisions.self_collisions_trigger = ik.collision_trigger

        # Static loads in the QP (hard): with the wheels revolute, a joint's configuration coordinate in placo's
        # model is its velocity index + 1 (the free-flyer has 7 coordinates and 6 velocities)
        model = self.robot.model
        self._gravity_data = model.createData()
        joints = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
        self._load_rows = np.array([self.robot.get_joint_v_offset(joint) for joint in joints])
        self._load_limit = np.concatenate([ik.static_torque_share(group) * config.group(group).array("torque")
                                           for group in MOTOR_GROUPS])
        self._load_joints = joints
        self._columns = {group: np.array([self.robot.get_joint_offset(joint) for joint in GROUP_JOINTS[group]])
                         for group in MOTOR_GROUPS}
        self.loads = None
        if ik.static_loads:
            self.loads = self.solver.add_joint_space_half_spaces_constraint(np.zeros((4 * len(joints), model.nq)),
                                                                            np.zeros(4 * len(joints)))
            self.loads.configure("static_loads", "hard", 1.0)

        self.position_only = {arm: False for arm in ARMS}
        self.target_frame = {arm: BASE_FRAME for arm in ARMS}
        self.has_target = {arm: False for arm in ARMS}
        self.external: set[str] = set()
        self.last_solve_time = 0.0
        self._velocity_scale = {group: 1.0 for group in MOTOR_GROUPS}
        self._closest = np.inf  # m: the closest listed pair at the last step's start
        self._positions = {g: np.zeros(len(GROUP_JOINTS[g])) for g in MOTOR_GROUPS}
        self._rest = {g: np.zeros(len(GROUP_JOINTS[g])) for g in MOTOR_GROUPS}  # the velocity of a group not given
        self._limits = {g: (config.group(g).array("position_lower"), config.group(g).array("position_upper"),
                            config.group(g).array("acceleration"), config.group(g).array("jerk"))
                        for g in MOTOR_GROUPS}
        self._pairs: dict[tuple[int, int], tuple[str, tuple[str, ...]]] = {}

    def _set_posture_reference(self, config: R1Config) -> None:
        for group in MOTOR_GROUPS:
            self._set_group(group, np.asarray(config.ready_pose[group], dtype=float))
        self.robot.update_kinematics()
        self._comfort = {arm: self.robot.get_T_world_frame(GRIPPER_FRAMES[arm])[:3, 3].copy() for arm in ARMS}
        self.balance.target_world = self.robot.com_world()

    # --- configuration ----------------------------------------------------------------------------------

    def _set_group(self, group: str, positions: np.ndarray) -> None:
        for joint, value in zip(GROUP_JOINTS[group], positions):
            self.robot.set_joint(joint, float(value))

    def set_positions(self, positions: dict[str, np.ndarray]) -> None:
        """Put the IK's configuration at ``positions`` (rad, driver order per motor group); targets unchanged."""
        for group, values in positions.items():
            self._set_group(group, values)
        self.robot.update_kinematics()

    def reset(self, positions: dict[str, np.ndarray]) -> None:
        """Start from ``positions``; every hand holds its current pose, and the balance task keeps the centre of
        mass (x) where it is there: from a pose the IK did not reach itself (a planned move's goal, a joint move's),
        pulling it to the ready pose's would swing the whole body at the IK's first step."""
        self.set_positions(positions)
        self.rebase()
        self.balance.target_world = self.robot.com_world()
        for arm in ARMS:
            self.clear_hand_target(arm)

    def set_base_free(self, free: bool) -> None:
        """Let the QP move the base (``free``), or keep it where it stands (its joints masked at zero)."""
        if free == self.base_free:
            return
        self.rebase()
        self.base_free = free
        for joint in BASE_JOINTS:
            if free:
                self.solver.unmask_dof(joint)
            else:
                self.solver.mask_dof(joint)
        self.base_motion.configure("base_motion", "soft", self.config.ik.base_motion_weight if free else 0.0)
        self.balance.configure("balance", "soft", 0.0 if free else self.config.ik.balance_weight)
        for arm in ARMS:
            if arm not in self.external:
                self._configure_hand(arm)

    def rebase(self) -> None:
        """Make ``base_link`` where the base stands now the IK's world again (the base joints back to zero): call it
        at each tick's start, before targets in odom are expressed in the world."""
        if any(self.robot.get_joint(joint) != 0.0 for joint in BASE_JOINTS):
            for joint in BASE_JOINTS:
                self.robot.set_joint(joint, 0.0)
            self.robot.update_kinematics()

    def set_base_displacement(self, displacement: np.ndarray) -> None:
        """Put the base joints at ``displacement`` (m, m, rad; the IK's world): a step not taken leaves it where it
        was."""
        for joint, value in zip(BASE_JOINTS, displacement):
            self.robot.set_joint(joint, float(value))
        self.robot.update_kinematics()

    def base_displacement(self) -> np.ndarray:
        """The base's displacement (m, m, rad) since :meth:`rebase`, in the IK's world (base_link at the tick's
        start)."""
        return np.array([self.robot.get_joint(joint) for joint in BASE_JOINTS])

    def set_hand_target(self, arm: str, pose: np.ndarray, position_only: bool = False,
                        frame: str = BASE_FRAME) -> None:
        """Track ``pose`` (4×4, in ``frame``: base_link, torso_link4, or odom, given in the IK's world: base_link at
        the tick's start) with ``arm``'s gripper link; orientation ignored if ``position_only``."""
        if frame == TORSO_FRAME:
            self.torso_hand_tasks[arm].T_a_b = pose
        else:
            self.hand_tasks[arm].T_world_frame = pose
            if frame == BASE_FRAME:
                self.base_hand_tasks[arm].T_a_b = pose
        if position_only != self.position_only[arm] or frame != self.target_frame[arm]:
            self.position_only[arm], self.target_frame[arm] = position_only, frame
            self._configure_hand(arm)
        self.has_target[arm] = True

    def _active_task(self, arm: str) -> placo.FrameTask | placo.RelativeFrameTask:
        """The task that tracks ``arm``'s target: the one of its frame (base_link's is the world's while the base
        is masked)."""
        frame = self.target_frame[arm]
        if frame == TORSO_FRAME:
            return self.torso_hand_tasks[arm]
        if frame == BASE_FRAME and self.base_free:
            return self.base_hand_tasks[arm]
        return self.hand_tasks[arm]

    def _configure_hand(self, arm: str) -> None:
        """Weights on the active task of ``arm`` (:meth:`_active_task`), none on the others."""
        ik = self.config.ik
        weights = (ik.position_weight, 0.0 if self.position_only[arm] else ik.orientation_weight)
        active = self._active_task(arm)
        for task, name in ((self.hand_tasks[arm], arm), (self.base_hand_tasks[arm], f"{arm}_in_base"),
                           (self.torso_hand_tasks[arm], f"{arm}_in_torso")):
            task.configure(name, "soft", *(weights if task is active else (0.0, 0.0)))
        reaching = self.base_free and self.target_frame[arm] == ODOM_FRAME and arm not in self.external
        self.reach_tasks[arm].configure(f"{arm}_reach", "soft", ik.reach_weight if reaching else 0.0)

    def clear_hand_target(self, arm: str, frame: str = BASE_FRAME) -> None:
        """Keep ``arm``'s hand where the IK has it now, in ``frame`` (base_link, or torso_link4: it turns with the
        torso)."""
        pose = self.hand_pose(arm, frame)
        if frame == TORSO_FRAME:
            self.torso_hand_tasks[arm].T_a_b = pose
        else:
            self.hand_tasks[arm].T_world_frame = pose
            self.base_hand_tasks[arm].T_a_b = pose
        if self.target_frame[arm] != frame:
            self.target_frame[arm] = frame
            self._configure_hand(arm)
        self.has_target[arm] = False

    def set_external(self, group: str, positions: np.ndarray | None) -> None:
        """Drive ``group`` from outside the IK (``positions`` in rad), or hand it back to the IK (None)."""
        joints = GROUP_JOINTS[group]
        if positions is None:
            if group in self.external:
                for joint in joints:
                    self.solver.unmask_dof(joint)
                self.external.discard(group)
                if group in ARMS:
                    self.robot.update_kinematics()
                    self.clear_hand_target(group)
                    self._configure_hand(group)
            return
        if group not in self.external:
            for joint in joints:
                self.solver.mask_dof(joint)
            self.external.add(group)
            if group in ARMS:
                self.hand_tasks[group].configure(group, "soft", 0.0, 0.0)
                self.base_hand_tasks[group].configure(f"{group}_in_base", "soft", 0.0, 0.0)
                self.torso_hand_tasks[group].configure(f"{group}_in_torso", "soft", 0.0, 0.0)
                self.reach_tasks[group].configure(f"{group}_reach", "soft", 0.0)
        self._set_group(group, positions)

    # --- solving ----------------------------------------------------------------------------------------

    def step(self, torso_yaw_lead: float = 0.0, velocities: dict[str, np.ndarray] | None = None,
             torso_braking: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One QP step; returns the new positions (rad) of every motor group. ``torso_yaw_lead`` (rad): where the
        torso's motion cost puts its yaw joint's rest, relative to where it is (the base's turn in this step, against
        it: a hand held in the world then turns with the torso's yaw rather than with its arm). ``velocities``
        (rad/s, per motor group the IK moves): each group's velocity over the last step, from which the static
        loads where its stop would end are reckoned, and from which the torso's may change by at most
        ``torso_braking·dt`` (a group not given: at rest, no such bound). ``torso_braking`` (rad/s²): the
        acceleration the torso's motors can give it, for its stop and its step (none: its configured limits)."""
        start = time.perf_counter()
        self.robot.update_kinematics()
        rest = {joint: self.robot.get_joint(joint) for joint in GROUP_JOINTS["torso"]}
        rest[GROUP_JOINTS["torso"][-1]] += torso_yaw_lead
        self.torso_motion.set_joints(rest)
        dt, given = self.solver.dt, velocities or {}
        self.continuity.set_joints({joint: self.robot.get_joint(joint) + float(v) * dt for group in MOTOR_GROUPS
                                    for joint, v in zip(GROUP_JOINTS[group], given.get(group, self._rest[group]))})
        if self.config.ik.self_collisions:
            self._slow_near_collisions()
        self._narrow_joint_limits(given.get("torso"), torso_braking)
        if self.loads is not None:
            self._bound_static_loads(given, torso_braking)
        if self.base_free:
            self._aim_reach()
        try:
            self.solver.solve(True)
        except RuntimeError:
            if not self.config.ik.self_collisions or self.collisions.self_collisions_margin <= self._closest:
                raise
            # The push out of a pair inside the margin can be impossible in a step: its other side held from
            # outside (a joint move going on into the pair, a paused group), or the damped velocity limits. Then no
            # pair may come closer than the closest is: a step that keeps still meets that (a soak logged 991
            # infeasible QPs in an hour, one stretch of 4.6 s every tick while every group was paused in contact)
            self.collisions.self_collisions_margin = self._closest
            self.solver.solve(True)
        self.robot.update_kinematics()
        self.last_solve_time = time.perf_counter() - start
        for group, values in self._positions.items():
            for i, joint in enumerate(GROUP_JOINTS[group]):
                values[i] = self.robot.get_joint(joint)
        return {group: values.copy() for group, values in self._positions.items()}

    def _bound_static_loads(self, velocities: dict[str, np.ndarray], torso_braking: np.ndarray | None) -> None:
        """This step's static-load rows. With ``g`` the gravity torques and ``G = ∂g/∂q`` at the IK's configuration
        (Pinocchio on placo's model, the base upright) and ``L`` the configured shares of the torque limits:
        ``G_i·Δ ≤ max(L_i − g_i, 0)`` and ``−G_i·Δ ≤ max(L_i + g_i, 0)``, for ``Δ = Δq`` (the step's end) and for
        ``Δ`` to where each moving group's stop from the step's velocity ``v = Δq/dt`` would end, ``Δq + d(v)``,
        the braking distance ``d`` (:func:`braking_distance`) linearised at the last step's velocity ``v₀``:
        ``d(v) ≈ d(v₀) + d'(v₀)·(v − v₀)``, ``d' = |v₀|/a + a/(2j)``. A joint within its share stays within it to
        first order; one beyond it may not go further beyond. That is the static torque guard's rule
        (``WholeBodyController._overloaded``), which refuses a step after the fact: before the IK knew it, it
        pressed against the refusals (a two-handed reach forward and up had 184 steps refused, and without the
        guard's retry from a step already taken it stalled 22–160 mm short at torso_joint1; now none are refused
        and both hands arrive)."""
        model, q, dt = self.robot.model, self.robot.state.q, self.solver.dt
        # The derivatives' pass leaves g(q) in ``data.g`` too (checked against computeGeneralizedGravity: 1e-13)
        slope = pin.computeGeneralizedGravityDerivatives(model, self._gravity_data, q)[self._load_rows]
        gravity = self._gravity_data.g[self._load_rows]
        # placo's half-spaces act on the configuration after the free-flyer (nq columns, the first 7 ignored):
        # A·(q + Δq) ≤ b
        end = np.zeros((len(self._load_rows), model.nq))
        end[:, 7:] = slope[:, 6:]
        rest, offset = end.copy(), np.zeros(len(self._load_rows))
        for group, velocity in velocities.items():
            _lower, _upper, acceleration, jerk = self._limits[group]
            if group == "torso" and torso_braking is not None:
                acceleration = torso_braking
            gain = braking_distance_slope(velocity, acceleration, jerk)  # d'(v₀), s
            columns = self._columns[group]
            rest[:, columns] *= 1.0 + gain / dt
            offset += slope[:, columns - 1] @ (braking_distance(velocity, acceleration, jerk) - gain * velocity)
        upper, lower = np.maximum(self._load_limit - gravity, 0.0), np.maximum(self._load_limit + gravity, 0.0)
        rows = np.vstack([end, -end, rest, -rest])
        self.loads.A = rows
        self.loads.b = rows[:, 7:] @ q[7:] + np.concatenate([upper, lower, upper - offset, lower + offset])

    def _aim_reach(self) -> None:
        """Each reach task's target: the point of the :data:`REACH_RADIUS` sphere around the hand's ready-pose place
        (base_link) nearest to where the hand is, the hand itself inside it."""
        base = self.robot.get_T_world_frame(BASE_FRAME)
        for arm, task in self.reach_tasks.items():
            offset = (base[:3, :3].T @ (self.robot.get_T_world_frame(GRIPPER_FRAMES[arm])[:3, 3] - base[:3, 3])
                      - self._comfort[arm])
            distance = float(np.linalg.norm(offset))
            task.target = self._comfort[arm] + offset * min(1.0, REACH_RADIUS / max(distance, 1e-9))

    def _narrow_joint_limits(self, torso_velocity: np.ndarray | None = None,
                             torso_acceleration: np.ndarray | None = None) -> None:
        """This step's position limits of every joint the IK moves: ``q − v_brake(q − lower)·dt`` to
        ``q + v_brake(upper − q)·dt`` within the operational limits, so that the IK slows down before a limit
        instead of stopping at it from full speed. A joint outside its range may only move back (its limit on that
        side is where it is). A group held from outside gets limits that hold where it is (placo keeps the limits
        of masked DoFs in the QP, and a box left from an earlier step would make it infeasible).

        The torso's step is also kept within ``(v ± a·dt)·dt`` of its last velocity ``v`` (inside this step's
        velocity limit), ``a`` = ``torso_acceleration`` (rad/s², the acceleration its motors can give it there, the
        controller's ``_torso_acceleration``) or its configured limit: it carries the whole upper body, and a step
        that stopped it at once asked its motors for more than their torque (the torso fell to its joint limit in
        the simulated R1, a two-handed reach). With the configured limit, the feedforward of its acceleration met
        the torque limit in 78 ticks of that reach (2 with the motors' acceleration). Its momentum is what the arms
        then correct. (The arms' steps have no such box: a one-step QP that carries their
        momentum wanders where the wrist nears its singularity, tests/test_stops.py.)"""
        dt = self.solver.dt
        for group in MOTOR_GROUPS:
            lower, upper, acceleration, jerk = self._limits[group]
            q = np.array([self.robot.get_joint(joint) for joint in GROUP_JOINTS[group]])
            if group in self.external:
                up, down = np.maximum(upper, q), np.minimum(lower, q)
            else:
                up = np.where(q < upper, np.minimum(upper, q + braking_speed(upper - q, acceleration, jerk) * dt), q)
                down = np.where(q > lower, np.maximum(lower, q - braking_speed(q - lower, acceleration, jerk) * dt),
                                q)
                if group == "torso" and torso_velocity is not None:
                    if torso_acceleration is not None:
                        acceleration = torso_acceleration
                    speed = self._velocity_scale[group] * self.config.group(group).array("velocity")
                    low = np.clip(torso_velocity - acceleration * dt, -speed, speed)
                    high = np.clip(torso_velocity + acceleration * dt, -speed, speed)
                    box_down, box_up = np.maximum(down, q + low * dt), np.minimum(up, q + high * dt)
                    empty = box_down > box_up  # a limit that asks for a harder stop than a_max: the limit wins
                    down = np.where(empty, np.clip(q + torso_velocity * dt, down, up), box_down)
                    up = np.where(empty, down, box_up)
            for joint, low, high in zip(GROUP_JOINTS[group], down, up):
                self.robot.set_joint_limits(joint, float(low), float(high))

    def _slow_near_collisions(self) -> None:
        """Velocity damper: each group's velocity limits shrink with its distance to a collision, from full at the
        trigger distance to APPROACH_FLOOR at the margin, so that the robot arrives at the margin slowly instead
        of stopping there from full speed (which a real arm, lagging its command, would overshoot)."""
        ik = self.config.ik
        nearest = {group: ik.collision_trigger for group in MOTOR_GROUPS}
        model = self.robot.collision_model
        for distance in self.robot.distances():
            if distance.min_distance >= ik.collision_trigger:
                continue
            for name in (model.geometryObjects[distance.objA].name, model.geometryObjects[distance.objB].name):
                side = name.split("_", 1)[0]
                group = f"{side}_arm" if side in ("left", "right") else "torso"
                nearest[group] = min(nearest[group], distance.min_distance)
        for group in MOTOR_GROUPS:
            share = (nearest[group] - ik.collision_margin) / (ik.collision_trigger - ik.collision_margin)
            scale = float(np.clip(share, APPROACH_FLOOR, 1.0))
            if scale != self._velocity_scale[group]:
                self._velocity_scale[group] = scale
                for joint, limit in zip(GROUP_JOINTS[group], self.config.group(group).velocity):
                    self.robot.set_velocity_limit(joint, scale * limit)
        # A pair already closer than the margin (a joint move may end there: joint moves are not refused for it)
        # cannot be pushed out to the margin in one step within the velocity limits, and the QP would be infeasible
        # at every step ("Infeasible QP"): this step's margin is then the closest pair's distance plus
        # RECOVERY_SPEED·dt, so that the pair leaves at that speed and no pair comes closer than it is. (Placo has
        # one margin for all pairs: while one pair is inside, the others may come as close as it.)
        self._closest = closest = min(nearest.values())
        self.collisions.self_collisions_margin = min(ik.collision_margin, closest + RECOVERY_SPEED * self.solver.dt)

    def hand_pose(self, arm: str, frame: str = BASE_FRAME) -> np.ndarray:
        """The IK's current pose of ``arm``'s gripper link (4×4) in ``frame`` (base_link, torso_link4, or odom: in
        the IK's world, base_link at the tick's start)."""
        pose = self.robot.get_T_world_frame(GRIPPER_FRAMES[arm])
        if frame == TORSO_FRAME:
            return np.linalg.inv(self.robot.get_T_world_frame(TORSO_FRAME)) @ pose
        if frame == BASE_FRAME and self.base_free:
            return np.linalg.inv(self.robot.get_T_world_frame(BASE_FRAME)) @ pose
        return pose

    def hand_error(self, arm: str) -> tuple[float, float]:
        """Position (m) and orientation (rad; 0 for position-only) error of ``arm``'s hand against its task, in the
        target's frame."""
        frame = self.target_frame[arm]
        pose = self.hand_pose(arm, frame)
        task = self._active_task(arm)
        target = task.T_world_frame if task is self.hand_tasks[arm] else task.T_a_b
        position_error = float(np.linalg.norm(target[:3, 3] - pose[:3, 3]))
        orientation_error = 0.0 if self.position_only[arm] else float(
            np.linalg.norm(pin.log3(pose[:3, :3].T @ target[:3, :3])))
        return position_error, orientation_error

    def status(self, torque_limited: list[str] | None = None) -> IKStatus:
        """Errors of each hand against its task target and, where not reached, the limiting cause
        (``torque_limited``: joints whose static load stopped the last step; after self-collision, joints whose
        static load stands within :data:`AT_TORQUE_SHARE` of its share: the QP's rows hold them there).

        Computes every pair's distance: call it at status rate, not every tick."""
        status = IKStatus(solve_time=self.last_solve_time)
        limiting_pairs: dict[str, list[str]] = {arm: [] for arm in ARMS}
        near = self.config.ik.collision_margin + COLLISION_NEAR
        for distance in self.robot.distances():
            pair, arms = self._pair(distance.objA, distance.objB)
            if distance.min_distance < status.min_distance:
                status.min_distance, status.closest_pair = float(distance.min_distance), pair
            if distance.min_distance <= near:
                for arm in arms:
                    if pair not in limiting_pairs[arm]:  # (a link of balls has several geometries)
                        limiting_pairs[arm].append(pair)
        at_limit = self._joints_at_limit()
        at_share = self._joints_at_torque_share()
        for arm in ARMS:
            if not self.has_target[arm]:
                continue
            position_error, orientation_error = self.hand_error(arm)
            reason = ""
            if position_error > REACHED_POSITION or orientation_error > REACHED_ORIENTATION:
                if torque_limited:
                    reason = "torque limit: " + ", ".join(torque_limited)
                elif limiting_pairs[arm]:
                    reason = "self-collision: " + ", ".join(limiting_pairs[arm])
                elif at_share:
                    reason = "torque limit: " + ", ".join(at_share)
                elif at_limit:
                    reason = "joint limit: " + ", ".join(at_limit)
                else:
                    reason = "out of reach"
            status.hands[arm] = HandStatus(position_error, orientation_error, reason)
        return status

    def _pair(self, a: int, b: int) -> tuple[str, tuple[str, ...]]:
        """The name of the collision pair of geometries ``a`` and ``b`` ("link/link") and the arms it involves."""
        key = (a, b)
        if key not in self._pairs:
            model = self.robot.collision_model
            names = [model.geometryObjects[i].name.rsplit("_", 1)[0] for i in key]
            arms = tuple(arm for arm in ARMS if any(name.startswith(arm.split("_")[0]) for name in names))
            self._pairs[key] = ("/".join(names), arms)
        return self._pairs[key]

    def _joints_at_torque_share(self) -> list[str]:
        """Joints whose static load at the IK's configuration is within :data:`AT_TORQUE_SHARE` of their share."""
        model = self.robot.model
        load = np.abs(pin.computeGeneralizedGravity(model, self._gravity_data, self.robot.state.q)[self._load_rows])
        return [joint for joint, over in zip(self._load_joints, load >= (1.0 - AT_TORQUE_SHARE) * self._load_limit)
                if over]

    def _joints_at_limit(self) -> list[str]:
        names = []
        for group in MOTOR_GROUPS:
            limits = self.config.group(group)
            for i, joint in enumerate(GROUP_JOINTS[group]):
                value = self.robot.get_joint(joint)
                if value <= limits.position_lower[i] + AT_LIMIT or value >= limits.position_upper[i] - AT_LIMIT:
                    names.append(joint)
        return names
