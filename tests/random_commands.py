"""Random valid commands, as a user's session sends them, for the in-process fuzz (``tests/test_safety.py``) and the
soak (``bench/soak.py``), each of which gives them its own form (core commands, ROS messages)."""

from __future__ import annotations

import numpy as np

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import MOTOR_GROUPS

KINDS = ("joints", "joints", "hand", "twist", "stroke", "free_drive")


def draw(rng: np.random.Generator, config: R1Config) -> tuple:
    """One random valid command:

    - ``("joints", group, positions)``: rad, driver order, near the ready pose (±0.1 torso, ±0.4 arms), in range;
    - ``("hand", side, offset)``: a position-only hand target ``offset`` (m, base_link, ±8 cm) from the hand;
    - ``("twist", (vx, vy, omega))``: a base twist (m/s, rad/s, each within ±0.4);
    - ``("stroke", side, stroke_mm)``: a gripper stroke (0 closed … 100 open);
    - ``("free_drive", side, enabled)``: free-drive on (30 %) or off.

    ``side`` is ``"left"`` or ``"right"``."""
    kind = str(rng.choice(KINDS))
    if kind == "joints":
        group = str(rng.choice(MOTOR_GROUPS))
        limits = config.group(group)
        spread = 0.1 if group == "torso" else 0.4
        target = np.clip(np.array(config.ready_pose[group]) + rng.uniform(-spread, spread, len(limits.kp)),
                         limits.position_lower, limits.position_upper)
        return kind, group, target
    if kind == "hand":
        return kind, str(rng.choice(["left", "right"])), rng.uniform(-0.08, 0.08, 3)
    if kind == "twist":
        return kind, tuple(float(x) for x in rng.uniform(-0.4, 0.4, 3))
    if kind == "stroke":
        return kind, str(rng.choice(["left", "right"])), float(rng.uniform(0.0, 100.0))
    return kind, str(rng.choice(["left", "right"])), bool(rng.random() < 0.3)
