"""The operator UI node behind ``r1-wbc ui``: a viser web page that shows the R1 live and commands it.

It uses only the controller's public interface (names from ``configs/r1.yaml`` ``topics``, prefix included):
driver feedback, ``/odom``, the measured hand poses and ``/r1_wbc/status`` in; hand targets, gripper strokes and
base twists out; the free-drive services (and an e-stop service, when one is on the graph). So it works the same
against the simulated R1 and the robot.

Frames: the page's world is ``odom`` (z up); the robot node is placed at the odometry pose and everything under it
(links, hand gizmos, markers) is in ``base_link``. Hand targets are sent with ``frame_id = base_link``.
Threads: ROS callbacks and the refresh timer run in the node's executor; viser's GUI and gizmo callbacks run in
viser's threads. Shared state is guarded by ``self.lock``.
"""

from __future__ import annotations

import errno
import math
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import viser
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from r1_wbc_msgs.msg import ControllerStatus, GroupStatus
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32
from std_srvs.srv import SetBool, Trigger

from r1_wbc.robot.config import R1Config
from r1_wbc.robot.model import BASE_FRAME, GRIPPER_FRAMES, TORSO_FRAME, RobotModel
from r1_wbc.ros import codec
from r1_wbc.ui.scene import (CAMERA_FOV_RAD, CAMERA_LOOK_AT, CAMERA_POSITION, ROBOT_NODE, RobotScene, read_visuals,
                             se3_to_wxyz_position, yaw_to_wxyz)
from r1_wbc.ui.teleop import PadLimits, format_status, pad_twist, yaw_of

SIDES = {"left": "left_arm", "right": "right_arm"}
FREE_DRIVE_SERVICE = "/r1_wbc/free_drive_{side}"  # the controller's services (not under the topic prefix)
ESTOP_SERVICE = "/r1_wbc/estop"  # std_srvs/Trigger, both used only if the controller offers them
RESET_SERVICE = "/r1_wbc/reset"  # releases the e-stop
STREAM_PERIOD_S = 1.0 / 30.0  # a dragged gizmo's poses are streamed at most at 30 Hz, only when they change
# The controller brakes a target stream that falls silent (safety.stream_timeout, 0.5 s). So after a release the
# released pose is sent once more, as a one-shot target, if the hand has not come within SETTLED_M of it by then.
RESEND_AFTER_S = 1.0
SETTLED_M = 0.005
STATUS_PANEL_PERIOD_S = 0.5
TARGET_LATCH_S = 1.0  # after a target is sent, the gizmo stays put this long even before the status says "ik"
OWN_TARGET_M = 0.01  # a commanded target this close to the last one sent from here is ours
HAND_GIZMO_SCALE_M = 0.25
PAD_SCALE_M = 0.35
PAD_HOME = (0.75, 0.0, 0.05)  # the base pad's rest position in base_link (m): in front of the base
FINGER_MAX_M = 0.05


def _fingers(msg: JointState, topic: str) -> np.ndarray:
    """Both finger positions (m) from a gripper's stroke feedback (mm; the two fingers share it)."""
    finger = min(max(codec.decode_gripper_feedback(msg, topic) / 2000.0, 0.0), FINGER_MAX_M)
    return np.array([finger, finger])


# The feedback that poses the drawing: model group -> (topic key, decoder to the group's positions).
FEEDBACK = {
    "left_arm": ("feedback_arm_left", lambda msg, topic: codec.decode_arm_feedback(msg, topic)[0].position),
    "right_arm": ("feedback_arm_right", lambda msg, topic: codec.decode_arm_feedback(msg, topic)[0].position),
    "torso": ("feedback_torso", lambda msg, topic: codec.decode_torso_feedback(msg, topic).position),
    "steering": ("feedback_chassis", lambda msg, topic: codec.decode_chassis_feedback(msg, topic).steering),
    "left_gripper": ("feedback_gripper_left", _fingers),
    "right_gripper": ("feedback_gripper_right", _fingers),
}


def _target(arm: GroupStatus | None) -> np.ndarray | None:
    """The commanded hand target's position (m, base_link) of an arm's status, None without one."""
    if arm is None or not arm.has_target:
        return None
    p = arm.target.position
    return np.array([p.x, p.y, p.z])


def _check_bindable(host: str, port: int) -> None:
    """Raise OSError, naming the host and port, unless a TCP server can listen on them now. (viser would try
    the following ports instead, forever if the host is not an address of this machine.)"""
    try:
        with socket.create_server((host, port)):
            pass
    except OSError as exc:
        reason = "is in use" if exc.errno == errno.EADDRINUSE else f"cannot be served: {exc.strerror or exc}"
        raise OSError(f"port {port} on {host} {reason}; pick another --host or --port") from None


@dataclass(frozen=True)
class UIOptions:
    """Where the page is served (``port`` 0: any free port), the scene refresh rate (Hz) and the base pad."""

    host: str = "127.0.0.1"
    port: int = 8080
    rate_hz: float = 25.0
    pad: PadLimits = field(default_factory=PadLimits)


@dataclass
class _Feedback:
    """The latest measurements: driver feedback per model group (serialized JointState, decoded only when drawn:
    the driver publishes at 200 Hz, the page needs 25 Hz), odometry (m, rad), measured hand poses (in torso_link4)
    and the status (with its receipt time, monotonic s)."""

    raw: dict[str, bytes] = field(default_factory=dict)
    odom: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hands: dict[str, pin.SE3] = field(default_factory=dict)
    status: ControllerStatus | None = None
    status_time: float | None = None


class OperatorNode(Node):
    """ROS node and viser server of the operator page. Call :meth:`stop` before destroying it."""

    def __init__(self, robot: RobotModel, config: R1Config, options: UIOptions, context: Context | None = None) -> None:
        super().__init__("r1_wbc_ui", context=context)
        self.robot = robot
        self.config = config
        self.options = options
        topics = config.topics
        self.lock = threading.Lock()
        self.feedback = _Feedback()
        # Gizmo poses (m and w, x, y, z in base_link): the latest not yet sent (throttled), and the released one
        # with its release time (monotonic s) until RESEND_AFTER_S has passed.
        self.dragging: dict[str, int | None] = {side: None for side in SIDES}  # id of the client dragging a gizmo
        self.pending: dict[str, tuple[np.ndarray, np.ndarray] | None] = {side: None for side in SIDES}
        self.released: dict[str, tuple[np.ndarray, np.ndarray, float] | None] = {side: None for side in SIDES}
        self.last_sent = {side: -math.inf for side in SIDES}
        self.last_target = {side: np.full(3, np.nan) for side in SIDES}  # last position sent (m, base_link)
        self.driving_client: int | None = None
        self.twist = (0.0, 0.0, 0.0)
        self.pad_home = (np.zeros(3), 0.0)  # world position (m) and yaw (rad) of the pad at rest
        self._last_panel = -math.inf

        for group, (key, _decoder) in FEEDBACK.items():
            self.create_subscription(JointState, topics.name(key), lambda raw, g=group: self._on_feedback(g, raw),
                                     qos_profile_sensor_data, raw=True)  # best-effort: connects to any driver
        for side in SIDES:
            self.create_subscription(PoseStamped, topics.name(f"pose_ee_arm_{side}"),
                                     lambda msg, s=side: self._on_hand(s, msg), 10)
        self.create_subscription(Odometry, topics.name("odom"), self._on_odom, 10)
        self.create_subscription(ControllerStatus, topics.name("status"), self._on_status, 10)
        self.target_pubs = {side: self.create_publisher(PoseStamped, topics.name(f"target_pose_arm_{side}"), 10)
                            for side in SIDES}
        self.gripper_pubs = {side: self.create_publisher(Float32, topics.name(f"target_gripper_{side}"), 10)
                             for side in SIDES}
        self.twist_type = topics.chassis_target_type
        self.twist_pub = self.create_publisher(codec.chassis_twist_type(self.twist_type),
                                               topics.name("target_speed_chassis"), 10)
        self.free_drive_clients = {side: self.create_client(SetBool, FREE_DRIVE_SERVICE.format(side=side))
                                   for side in SIDES}
        self.estop_client = self.create_client(Trigger, ESTOP_SERVICE)
        self.reset_client = self.create_client(Trigger, RESET_SERVICE)

        visuals = read_visuals(robot.urdf_path)
        for skipped in visuals.skipped:
            self.get_logger().warning(f"not drawn (primitives only): {skipped}")
        _check_bindable(options.host, options.port)
        self.server = viser.ViserServer(host=options.host, port=options.port, verbose=False)
        if options.port not in (0, self.server.get_port()):  # taken since the check: viser moved on silently
            port = self.server.get_port()
            self.server.stop()
            raise OSError(f"port {options.port} on {options.host} is in use (the next free one was {port}); "
                          "pick another with --port")
        self._build_scene(visuals)
        self._build_gui()
        self.timer = self.create_timer(1.0 / options.rate_hz, self._refresh)
        self.get_logger().info(f"operator UI at http://{options.host}:{self.server.get_port()}")

    @property
    def url(self) -> str:
        return f"http://{self.options.host}:{self.server.get_port()}"

    # --- page ---------------------------------------------------------------------------------------------

    def _build_scene(self, visuals) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        self.server.initial_camera.position = CAMERA_POSITION
        self.server.initial_camera.look_at = CAMERA_LOOK_AT
        self.server.initial_camera.fov = CAMERA_FOV_RAD
        scene.add_grid("/floor", width=10.0, height=10.0, cell_size=0.25, section_size=1.0)
        self.robot_scene = RobotScene(self.server, self.robot, visuals)
        self.gizmos = {}
        self.measured = {}
        self.commanded = {}
        for side in SIDES:
            gizmo = scene.add_transform_controls(f"{ROBOT_NODE}/target_{side}", scale=HAND_GIZMO_SCALE_M,
                                                 depth_test=False, visible=False)
            gizmo.on_update(self._gizmo_callback(side))
            self.gizmos[side] = gizmo
            self.measured[side] = scene.add_frame(f"{ROBOT_NODE}/measured_{side}", axes_length=0.08,
                                                  axes_radius=0.005, visible=False)
            self.commanded[side] = scene.add_icosphere(f"{ROBOT_NODE}/commanded_{side}", radius=0.018,
                                                       color=(255, 210, 0), opacity=0.7, visible=False)
        self.pad = scene.add_transform_controls("/base_pad", scale=PAD_SCALE_M, active_axes=(True, True, False),
                                                disable_sliders=True, depth_test=False)
        self.pad.on_update(self._pad_callback)
        self.server.on_client_disconnect(self._on_client_disconnect)

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**R1 operator**: drag a hand's gizmo to move it; drag the floor gizmo in front of the "
                         "base to drive (release stops).")
        self.action_text = gui.add_markdown("*waiting for driver feedback*")
        gui.add_button("Hold all", color="red", hint="both arms hold where they are; the base stops").on_click(
            lambda _event: self._hold_all())
        gui.add_button("E-stop", color="red", hint=f"stops the base and calls {ESTOP_SERVICE}").on_click(
            lambda _event: self._estop())
        gui.add_button("Reset e-stop", hint=f"calls {RESET_SERVICE}").on_click(
            lambda _event: self._trigger("reset e-stop", self.reset_client))
        self.mode_text = {}
        self.stroke_sliders = {}
        limits = self.config.gripper
        for side in SIDES:
            with gui.add_folder(f"{side.capitalize()} arm"):
                self.mode_text[side] = gui.add_markdown("mode: ?")
                gui.add_button(f"Hold {side}").on_click(lambda _e, s=side: self._free_drive(s, False))
                gui.add_button(f"Free-drive {side}").on_click(lambda _e, s=side: self._free_drive(s, True))
                gui.add_button(f"Open {side} gripper").on_click(
                    lambda _e, s=side: self._gripper_button(s, limits.stroke_max_mm))
                gui.add_button(f"Close {side} gripper").on_click(
                    lambda _e, s=side: self._gripper_button(s, limits.stroke_min_mm))
                slider = gui.add_slider(f"{side.capitalize()} stroke (mm)", min=limits.stroke_min_mm,
                                        max=limits.stroke_max_mm, step=1.0, initial_value=limits.stroke_max_mm)
                slider.on_update(lambda event, s=side: self._gripper(s, float(event.target.value)))
                self.stroke_sliders[side] = slider
        with gui.add_folder("Base"):
            pad = self.options.pad
            gui.add_markdown(f"Pad: {pad.reach_m:.2f} m = {pad.max_linear_m_s:.2f} m/s, "
                             f"{math.degrees(pad.reach_rad):.0f}° = {pad.max_angular_rad_s:.2f} rad/s.")
            self.twist_text = gui.add_markdown("twist: 0")
            gui.add_button("Stop base").on_click(lambda _event: self._stop_base())
        with gui.add_folder("Controller status"):
            self.status_text = gui.add_markdown(format_status(None, 0.0))

    def _report(self, text: str, error: bool = False) -> None:
        """Show ``text`` as the page's last action and log it."""
        (self.get_logger().warning if error else self.get_logger().info)(text)
        self.action_text.content = f"**{text}**" if error else text

    # --- commands -----------------------------------------------------------------------------------------

    def _gizmo_callback(self, side: str):
        """An ``async`` gizmo callback for ``side``: viser awaits those on its event loop, in phase order."""
        async def callback(event: viser.TransformControlsEvent) -> None:
            self._on_gizmo(side, event)
        return callback

    async def _pad_callback(self, event: viser.TransformControlsEvent) -> None:
        self._on_pad(event)

    def _on_gizmo(self, side: str, event: viser.TransformControlsEvent) -> None:
        """Stream the dragged pose as the hand's target: sent now if STREAM_PERIOD_S has passed since the last one
        (else by the refresh timer), the release pose always."""
        pose = (np.array(event.target.position, dtype=float), np.array(event.target.wxyz, dtype=float))
        now = time.monotonic()
        with self.lock:
            self.dragging[side] = None if event.phase == "end" else event.client_id
            self.released[side] = (*pose, now) if event.phase == "end" else None
            send = event.phase == "end" or now - self.last_sent[side] >= STREAM_PERIOD_S
            self.pending[side] = None if send else pose
            if send:
                self.last_sent[side] = now
        if send:
            self._send_hand_target(side, *pose)

    def _send_hand_target(self, side: str, position: np.ndarray, wxyz: np.ndarray) -> None:
        """Publish a gripper_link target (position in m, quaternion w, x, y, z; both in base_link)."""
        msg = PoseStamped()
        msg.header.frame_id = BASE_FRAME
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        w, x, y, z = (float(v) for v in wxyz / np.linalg.norm(wxyz))
        msg.pose.orientation.w, msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z = w, x, y, z
        self.target_pubs[side].publish(msg)
        with self.lock:
            self.last_target[side] = np.array(position, dtype=float)

    def _free_drive(self, side: str, enabled: bool) -> None:
        """Free-drive (True) or hold (False) one arm through the controller's service."""
        client = self.free_drive_clients[side]
        what = f"{'free-drive' if enabled else 'hold'} {side} arm"
        if not client.service_is_ready():
            self._report(f"{what}: service {client.srv_name} is not on the graph (is r1-wbc run up?)", error=True)
            return
        with self.lock:
            self.last_sent[side] = -math.inf  # the gizmo follows the hand again
            self.pending[side] = self.released[side] = None
        future = client.call_async(SetBool.Request(data=enabled))
        future.add_done_callback(lambda f: self._report_response(what, f))

    def _report_response(self, what: str, future) -> None:
        response = future.result()
        if response is None:
            self._report(f"{what}: no answer", error=True)
        else:
            self._report(f"{what}: {response.message}", error=not response.success)

    def _gripper(self, side: str, stroke_mm: float) -> None:
        """Send a gripper stroke target (mm)."""
        self.gripper_pubs[side].publish(Float32(data=float(stroke_mm)))
        self._report(f"{side} gripper to {stroke_mm:.0f} mm")

    def _gripper_button(self, side: str, stroke_mm: float) -> None:
        """Open or close: move the slider (its callback sends the stroke), or send again if it is there."""
        slider = self.stroke_sliders[side]
        if slider.value == stroke_mm:
            self._gripper(side, stroke_mm)
        else:
            slider.value = stroke_mm

    def _hold_all(self) -> None:
        self._stop_base()
        for side in SIDES:
            self._free_drive(side, False)

    def _estop(self) -> None:
        self._stop_base()
        self._trigger("e-stop", self.estop_client)

    def _trigger(self, what: str, client) -> None:
        """Call a std_srvs/Trigger service of the controller, if it offers it, and report the answer."""
        if not client.service_is_ready():
            self._report(f"{what}: service {client.srv_name} is not on the graph (this controller has none)",
                         error=True)
            return
        client.call_async(Trigger.Request()).add_done_callback(lambda f: self._report_response(what, f))

    def _on_pad(self, event: viser.TransformControlsEvent) -> None:
        """The base pad: its offset from rest is the twist while it is held; releasing it stops the base."""
        if event.phase == "end":
            self._report("base pad released: base stopped")
            self._stop_base()
            return
        if event.phase == "start":
            self._report("base pad held: driving")
        home, home_yaw = self.pad_home
        offset = np.asarray(event.target.position, dtype=float) - home
        c, s = math.cos(home_yaw), math.sin(home_yaw)
        local = (c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1])
        turn = math.remainder(yaw_of(event.target.wxyz) - home_yaw, math.tau)
        twist = pad_twist(local, turn, self.options.pad)
        with self.lock:
            self.driving_client = event.client_id
            self.twist = twist

    def _stop_base(self) -> None:
        """Stop driving: publish a zero twist and put the pad back at rest (it follows the base again)."""
        with self.lock:
            self.driving_client = None
            self.twist = (0.0, 0.0, 0.0)
        self._publish_twist((0.0, 0.0, 0.0))

    def _publish_twist(self, twist: tuple[float, float, float]) -> None:
        self.twist_pub.publish(codec.encode_chassis_twist(twist, self.get_clock().now().nanoseconds * 1e-9,
                                                          self.twist_type))

    def _on_client_disconnect(self, client: viser.ClientHandle) -> None:
        with self.lock:
            lost_pad = self.driving_client == client.client_id
            for side in SIDES:  # a drag it held has ended (the last pose sent stays the target)
                if self.dragging[side] == client.client_id:
                    self.dragging[side] = None
        if lost_pad:
            self._report("the page driving the base disconnected: base stopped", error=True)
            self._stop_base()

    # --- measurements -------------------------------------------------------------------------------------

    def _on_feedback(self, group: str, raw: bytes) -> None:
        with self.lock:
            self.feedback.raw[group] = raw

    def _positions(self, raw: dict[str, bytes]) -> dict[str, np.ndarray]:
        """Positions per model group (driver order; rad, fingers in m) from the latest serialized feedback."""
        positions = {}
        for group, data in raw.items():
            key, decoder = FEEDBACK[group]
            try:
                positions[group] = decoder(deserialize_message(data, JointState), self.config.topics.name(key))
            except codec.CodecError as exc:
                self.get_logger().error(f"rejected feedback: {exc}", throttle_duration_sec=1.0)
        return positions

    def _on_odom(self, msg: Odometry) -> None:
        o = msg.pose.pose.orientation
        with self.lock:
            self.feedback.odom = (msg.pose.pose.position.x, msg.pose.pose.position.y, yaw_of((o.w, o.x, o.y, o.z)))

    def _on_hand(self, side: str, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        pose = pin.SE3(pin.Quaternion(o.w, o.x, o.y, o.z).normalized().matrix(), np.array([p.x, p.y, p.z]))
        with self.lock:
            self.feedback.hands[side] = pose

    def _on_status(self, msg: ControllerStatus) -> None:
        with self.lock:
            self.feedback.status = msg
            self.feedback.status_time = time.monotonic()

    # --- refresh (timer) ----------------------------------------------------------------------------------

    def _refresh(self) -> None:
        """Pose the drawing from the latest feedback; stream the held hand targets and the pad's twist."""
        now = time.monotonic()
        with self.lock:
            raw = dict(self.feedback.raw)
            odom = self.feedback.odom
            hands = dict(self.feedback.hands)
            status = self.feedback.status
            status_time = self.feedback.status_time
            pending = {side: pose for side, pose in self.pending.items()
                       if pose is not None and now - self.last_sent[side] >= STREAM_PERIOD_S}
            for side in pending:
                self.pending[side] = None
                self.last_sent[side] = now
            released = {side: r for side, r in self.released.items() if r is not None and now - r[2] >= RESEND_AFTER_S}
            for side in released:
                self.released[side] = None
            idle = {side: self.dragging[side] is None and self.released[side] is None
                    and now - self.last_sent[side] > TARGET_LATCH_S for side in SIDES}
            last_target = dict(self.last_target)
            driving = self.driving_client is not None
            twist = self.twist
        for side, pose in pending.items():
            self._send_hand_target(side, *pose)
        if driving:
            self._publish_twist(twist)
        groups = {group.name: group for group in status.groups} if status is not None else {}
        arms = {side: groups.get(arm) for side, arm in SIDES.items()}
        positions = self._positions(raw)
        missing = [g for g in ("torso", "left_arm", "right_arm") if g not in positions]
        if missing:
            if now - self._last_panel >= STATUS_PANEL_PERIOD_S:
                self._last_panel = now
                self.action_text.content = f"*waiting for driver feedback from {', '.join(missing)}*"
            return
        q = self.robot.configuration(positions)
        frames = self.robot.frame_poses(q, [TORSO_FRAME, *GRIPPER_FRAMES.values()], BASE_FRAME)
        for side, (position, wxyz, _at) in released.items():
            if np.linalg.norm(frames[GRIPPER_FRAMES[SIDES[side]]].translation - position) > SETTLED_M:
                self._send_hand_target(side, position, wxyz)
        with self.server.atomic():
            self.robot_scene.update(q, odom[:2], odom[2])
            for side, arm in SIDES.items():
                if side in hands:
                    self.measured[side].wxyz, self.measured[side].position = se3_to_wxyz_position(
                        frames[TORSO_FRAME] * hands[side])
                    self.measured[side].visible = True
                target = _target(arms[side])
                self.commanded[side].visible = target is not None
                if target is not None:
                    self.commanded[side].position = target
                gizmo = self.gizmos[side]
                ours = (arms[side] is not None and arms[side].mode == "ik" and target is not None
                        and bool(np.linalg.norm(target - last_target[side]) < OWN_TARGET_M))
                if idle[side] and not ours:  # the gizmo rests on the measured hand unless our target is active
                    gizmo.wxyz, gizmo.position = se3_to_wxyz_position(frames[GRIPPER_FRAMES[arm]])
                gizmo.visible = True
            if not driving:
                c, s = math.cos(odom[2]), math.sin(odom[2])
                home = np.array([odom[0] + c * PAD_HOME[0] - s * PAD_HOME[1],
                                 odom[1] + s * PAD_HOME[0] + c * PAD_HOME[1], PAD_HOME[2]])
                self.pad_home = (home, odom[2])
                self.pad.position, self.pad.wxyz = home, yaw_to_wxyz(odom[2])
        if now - self._last_panel >= STATUS_PANEL_PERIOD_S:
            self._last_panel = now
            self._refresh_panel(arms, status, now - status_time if status_time is not None else 0.0, twist)

    def _refresh_panel(self, arms: dict[str, GroupStatus | None], status: ControllerStatus | None, age_s: float,
                       twist: tuple[float, float, float]) -> None:
        """The arms' modes (with the target's position error, shown in mm, while one is active), the twist (m/s,
        rad/s) and the status panel (``age_s``: s since the status was received)."""
        for side, arm in arms.items():
            text = f"mode: **{arm.mode if arm is not None else '?'}**"
            if arm is not None and arm.has_target:
                text += f", target error {arm.target_position_error * 1000.0:.1f} mm"
            self.mode_text[side].content = text
        self.twist_text.content = f"twist: vx {twist[0]:.2f} m/s, vy {twist[1]:.2f} m/s, wz {twist[2]:.2f} rad/s"
        self.status_text.content = format_status(status, age_s)
        if self.action_text.content.startswith("*waiting"):
            self.action_text.content = "ready"

    def stop(self) -> None:
        """Stop the base if this page drives it, and stop serving."""
        with self.lock:
            driving = self.driving_client is not None
        if driving:
            self._stop_base()
        self.server.stop()
