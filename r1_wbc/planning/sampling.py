"""Random configurations the R1 can hold: the source of reachable hand targets for tests and benchmarks.

A configuration of the torso and arms (uniform in the configured operational ranges; the other joints as given)
is *holdable* when

- its static loads, Pinocchio's ``g(q)`` with the configured hand payloads, stay within ``torso_share`` of each
  torso joint's configured torque limit and ``arm_share`` of each arm joint's;
- its centre of mass lies within ``com_radius`` (m, horizontally in ``base_link``) of the ready pose's;
- coal's exact distance between every pair the goal solver keeps apart is at least ``clearance`` (m).

The hand poses of such a configuration are targets that some configuration reaches and holds, whatever a solver
makes of them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from r1_wbc.control.self_collision import SelfCollisions
from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import GRIPPER_FRAMES, MOTOR_GROUPS, RobotModel


def ready_configuration(robot: RobotModel, config: R1Config) -> np.ndarray:
    """The model configuration with torso and arms at the configured ready pose (other joints neutral)."""
    q = robot.neutral()
    for group in MOTOR_GROUPS:
        robot.set_group(q, group, np.asarray(config.ready_pose[group], float))
    return q


class HoldableSampler:
    """Draws holdable configurations (see the module docstring) of ``robot`` under ``config``."""

    def __init__(self, robot: RobotModel, config: R1Config, collisions: SelfCollisions, torso_share: float = 0.65,
                 arm_share: float = 0.85, com_radius: float = 0.10, clearance: float = 0.03) -> None:
        self.robot, self.config, self.collisions = robot, config, collisions
        self.com_radius, self.clearance = com_radius, clearance
        self.model = robot.model.copy()
        for arm, payload in config.payloads.items():
            if payload.mass > 0.0:
                frame = self.model.frames[self.model.getFrameId(GRIPPER_FRAMES[arm])]
                mass = pin.Inertia.FromSphere(payload.mass, 0.0)
                mass.lever = frame.placement.act(np.asarray(payload.com, float))
                self.model.inertias[frame.parentJoint] = self.model.inertias[frame.parentJoint] + mass
        self.data = self.model.createData()
        self.index = {group: robot.v_index[group] for group in MOTOR_GROUPS}
        shares = {"torso": torso_share, "left_arm": arm_share, "right_arm": arm_share}
        self.bounds = {group: shares[group] * config.group(group).array("torque") for group in MOTOR_GROUPS}
        self.ready_com = self.com(ready_configuration(robot, config))

    def com(self, q: np.ndarray) -> np.ndarray:
        """The centre of mass (m, ``base_link``) at ``q``."""
        return pin.centerOfMass(self.model, self.data, q).copy()

    def why_not(self, q: np.ndarray) -> str:
        """Why ``q`` is not holdable, or "" if it is."""
        torques = pin.computeGeneralizedGravity(self.model, self.data, q)
        for group, index in self.index.items():
            excess = np.abs(torques[index]) - self.bounds[group]
            if np.any(excess > 0.0):
                return f"{group} static torque beyond its share by {excess.max():.1f} Nm"
        offset = float(np.linalg.norm((self.com(q) - self.ready_com)[:2]))
        if offset > self.com_radius:
            return f"centre of mass {offset * 100:.0f} cm from the ready pose's"
        distance, pair = self.collisions.closest(q)
        if distance < self.clearance:
            return f"{pair} {distance * 1e3:.0f} mm apart"
        return ""

    def draw(self, rng: np.random.Generator, base: np.ndarray, accept: Callable[[np.ndarray], bool] | None = None,
             max_tries: int = 100_000) -> np.ndarray:
        """A holdable configuration: ``base`` with torso and arms uniform in their ranges (and ``accept(q)``)."""
        for _ in range(max_tries):
            q = base.copy()
            for group in MOTOR_GROUPS:
                section = self.config.group(group)
                self.robot.set_group(q, group, rng.uniform(section.array("position_lower"),
                                                           section.array("position_upper")))
            if (accept is None or accept(q)) and not self.why_not(q):
                return q
        raise RuntimeError(f"no holdable configuration in {max_tries} draws")
