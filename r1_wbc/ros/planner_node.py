"""The planner on ROS 2: ``r1-wbc planner``, whole-body goal configurations as a service, outside the control loop.

A process of its own, so that a search of tens to hundreds of milliseconds never takes the controller's CPU or
its GIL. It keeps the latest ``/joint_states`` (the controller publishes every joint of the model there) as the
current configuration, and answers ``/r1_wbc/check_reach`` (r1_wbc_msgs/CheckReach): whether the hands can reach
the given poses from where the base is, with the residual, the configuration and what stands in the way
(:class:`r1_wbc.planning.goal.GoalSolver`), from the start configuration the request gives (the controller sends
its commanded one) or the latest ``/joint_states``, the request's ``fixed_groups`` kept where they are. Nothing
moves: the controller moves to the answers it asked for itself (:mod:`r1_wbc.ros.plan_link`). Where the hands are
out of reach from where the base is, a second search with the base's planar pose free says where it would have to
stand (``base_displacement``; ``move_base`` asks for that search alone). At start, in a
background thread, it draws the solver's bank of seed configurations (seconds) and loads (or, the first time on a
machine, compiles: about 30 s) the solver's constraints as machine code; until then it answers with CasADi's
virtual machine, a few times slower.
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from r1_wbc_msgs.srv import CheckReach
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from r1_wbc.planning.goal import GoalSolver, HandTarget
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import BASE_FRAME, GROUP_JOINTS, MOTOR_GROUPS, TORSO_FRAME, RobotModel

SIDES = {"left": "left_arm", "right": "right_arm"}
FRAMES = (BASE_FRAME, TORSO_FRAME)


class PlannerNode(Node):
    """Serves ``/r1_wbc/check_reach`` from the latest ``/joint_states`` (see the module docstring)."""

    def __init__(self, robot: RobotModel, config: R1Config, compile_constraints: bool = True) -> None:
        super().__init__("r1_wbc_planner")
        self.robot = robot
        self.solver = GoalSolver(robot, config)
        self._q: np.ndarray | None = None
        self._names = {name: i for i, name in enumerate(robot.model.names)}
        # Best-effort, the latest only: it matches a reliable or a best-effort publisher, and a slow search never
        # makes the controller's writer keep samples for it.
        self.create_subscription(JointState, "/joint_states", self._on_joint_states,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        # One executor thread: a search holds /joint_states back, and is made from the configuration at its start.
        self.create_service(CheckReach, "/r1_wbc/check_reach", self._check_reach)
        threading.Thread(target=self._prepare, args=(compile_constraints,), name="r1_wbc_planner_prepare",
                         daemon=True).start()

    def _prepare(self, compile_constraints: bool) -> None:
        """The solver's seed bank drawn, then (``compile_constraints``) its constraints compiled, off the executor."""
        self.solver.prepare()
        if not compile_constraints:
            return
        try:
            self.solver.compile()
            self.get_logger().info("goal solver constraints compiled (machine code)")
        except Exception as exc:  # a missing C compiler: the virtual machine answers, slower
            self.get_logger().warning(f"goal solver constraints not compiled ({exc}); using CasADi's virtual machine")

    def _on_joint_states(self, msg: JointState) -> None:
        self._q = self._with_positions(self.robot.neutral() if self._q is None else self._q, msg.name, msg.position)

    def _with_positions(self, q: np.ndarray, names, positions) -> np.ndarray:
        """``q`` with the named joints at ``positions`` (rad; unknown names and non-finite values skipped)."""
        q = q.copy()
        model = self.robot.model
        for name, position in zip(names, positions):
            joint = self._names.get(name)
            if joint is None or not np.isfinite(position):
                continue
            index = model.joints[joint].idx_q
            if model.joints[joint].nq == 2:  # a continuous joint: (cos, sin)
                q[index], q[index + 1] = np.cos(position), np.sin(position)
            else:
                q[index] = position
        return q

    def _target(self, arm: str, pose: PoseStamped, q: np.ndarray) -> HandTarget:
        """``pose`` as a target in base_link (a torso_link4 pose is taken at the current configuration)."""
        frame = pose.header.frame_id.lstrip("/")
        if frame not in FRAMES:
            raise ValueError(f"{arm} target in frame {frame!r}: expected one of {', '.join(FRAMES)}")
        p, o = pose.pose.position, pose.pose.orientation
        quaternion = np.array([o.x, o.y, o.z, o.w], float)
        position = np.array([p.x, p.y, p.z], float)
        if not (np.isfinite(position).all() and np.isfinite(quaternion).all()):
            raise ValueError(f"{arm} target has non-finite values")
        norm = float(np.linalg.norm(quaternion))
        if norm != 0.0 and abs(norm - 1.0) > 1e-3:
            raise ValueError(f"{arm} target orientation is not a unit quaternion (norm {norm:.4f}; all zeros: "
                             "position only)")
        rotation = pin.Quaternion(*(quaternion[[3, 0, 1, 2]] / norm)).toRotationMatrix() if norm else None
        if frame == TORSO_FRAME:
            torso = self.robot.frame_pose(q, TORSO_FRAME)
            position = torso.act(position)
            rotation = torso.rotation @ rotation if rotation is not None else None
        return HandTarget(arm, position, rotation)

    def _check_reach(self, request: CheckReach.Request, response: CheckReach.Response) -> CheckReach.Response:
        q = self._q
        if q is None:
            response.message = "no /joint_states yet: is the controller running?"
            return response
        try:
            if len(request.start_joint_names) != len(request.start_positions):
                raise ValueError(f"{len(request.start_joint_names)} start_joint_names but "
                                 f"{len(request.start_positions)} start_positions")
            unknown = [name for name in request.start_joint_names if name not in self._names]
            if unknown:
                raise ValueError(f"start_joint_names {unknown} are not joints of the model")
            q = self._with_positions(q, request.start_joint_names, request.start_positions)
            targets = [self._target(arm, getattr(request, side), q) for side, arm in SIDES.items()
                       if getattr(request, side).header.frame_id]
            if not targets:
                raise ValueError("no target: give a pose (with its frame_id) for left, right or both")
            if not (np.isfinite(request.time_budget) and 0.0 <= request.time_budget <= 30.0):
                raise ValueError(f"time_budget {request.time_budget} s: expected 0 (the default) to 30 s")
            fixed = list(request.fixed_groups)
            if any(group not in MOTOR_GROUPS for group in fixed):
                raise ValueError(f"fixed_groups {fixed}: expected some of {', '.join(MOTOR_GROUPS)}")
            if any(t.arm in fixed for t in targets):
                raise ValueError(f"fixed_groups {fixed} include an arm that has a target")
        except ValueError as exc:
            response.message = f"refused: {exc}"
            return response
        budget, self.solver.time_budget = self.solver.time_budget, request.time_budget or self.solver.time_budget
        try:
            goal = self.solver.solve(q, targets, fixed, move_base=request.move_base, route=True)
            message = goal.message
            if request.move_base:
                response.base_displacement = [float(v) for v in goal.base]
            elif not goal.reached:  # from where could they be reached?
                elsewhere = self.solver.solve(q, targets, fixed, move_base=True)
                if elsewhere.reached:
                    response.base_displacement = [float(v) for v in elsewhere.base]
                    x, y, yaw = elsewhere.base
                    message += f"; reachable with the base moved by ({x:+.2f} m, {y:+.2f} m, {yaw:+.2f} rad)"
                else:
                    message += "; not with the base moved either"
        finally:
            self.solver.time_budget = budget
        response.reachable, response.message = goal.reached, message
        response.arms = [t.arm for t in targets]
        response.position_error = [goal.position_error[t.arm] for t in targets]
        response.orientation_error = [goal.orientation_error[t.arm] for t in targets]
        if goal.q is not None:
            response.joint_names = [joint for group in MOTOR_GROUPS for joint in GROUP_JOINTS[group]]
            response.positions = [float(v) for group in MOTOR_GROUPS for v in self.robot.get_group(goal.q, group)]
            response.via_positions = [float(v) for via in goal.vias for group in MOTOR_GROUPS
                                      for v in self.robot.get_group(via, group)]
        response.clearance, response.torque_share = goal.clearance, goal.torque_share
        response.solve_time = goal.solve_time
        self.get_logger().info(f"check_reach {', '.join(response.arms)}: {message} "
                               f"({goal.solve_time * 1e3:.0f} ms, {goal.attempts} starts)")
        return response
