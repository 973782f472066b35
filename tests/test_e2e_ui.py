"""End-to-end: ``r1-wbc ui`` against the simulated R1 and the controller, driven in headless Chromium.

The page must load with no console error and fetch nothing from outside its own server, draw the robot, move the
simulated left hand where its gizmo is dragged (a real mouse drag on the gizmo's arrow), switch the left arm to
free-drive from its button, and drive the base only while the base pad is held.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped, TwistStamped
from harness import Stack
from nav_msgs.msg import Odometry
from PIL import Image
from playwright.sync_api import sync_playwright

from r1_wbc.robot.model import GRIPPER_FRAMES
from r1_wbc.ui.app import HAND_GIZMO_SCALE_M, PAD_HOME, PAD_SCALE_M
from r1_wbc.ui.scene import CAMERA_FOV_RAD, CAMERA_LOOK_AT, CAMERA_POSITION

CHROMIUM = "/usr/bin/chromium"
# Playwright's screenshot first waits for document.fonts.ready, which under this machine's load once did not
# resolve within the 30 s timeout (the page had rendered; it loads no web fonts). Its driver, started by
# sync_playwright(), reads this switch from the environment (microsoft/playwright PR 28226).
os.environ.setdefault("PW_TEST_SCREENSHOT_NO_FONTS_READY", "1")
# A screenshot waits for a frame of the WebGL view, drawn by SwiftShader on the CPU: under a loaded 2-core machine
# one took more than Playwright's default 30 s (once, with the page up and answering).
SHOT_TIMEOUT_MS = 120_000
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 # WebGL without a GPU: ANGLE on SwiftShader (Chromium asks for the "unsafe" opt-in since 2024).
                 "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1280, "height": 800}
SHOT = Path("/tmp/ui_shot.png")
# The 3D view's canvas (the largest; viser keeps smaller ones for other uses), in page pixels.
LARGEST_CANVAS = """() => {
  let best = null;
  for (const canvas of document.querySelectorAll("canvas")) {
    const r = canvas.getBoundingClientRect();
    if (best === null || r.width * r.height > best.width * best.height)
      best = {x: r.x, y: r.y, width: r.width, height: r.height};
  }
  return best;
}"""  # a copy of the screenshot, for people to look at


def project(point: np.ndarray, box: dict) -> tuple[float, float]:
    """Pixel (page coordinates) of a world point (m) seen by the page's initial camera (three.js perspective,
    vertical field of view, z up) in the canvas ``box``."""
    eye, target = np.asarray(CAMERA_POSITION), np.asarray(CAMERA_LOOK_AT)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(point) - eye
    depth, tan = d @ forward, math.tan(CAMERA_FOV_RAD / 2.0)
    x_ndc = (d @ right) / (depth * tan * box["width"] / box["height"])
    y_ndc = (d @ up) / (depth * tan)
    return box["x"] + (x_ndc + 1.0) / 2.0 * box["width"], box["y"] + (1.0 - y_ndc) / 2.0 * box["height"]


def drag(page, start: tuple[float, float], end: tuple[float, float], steps: int = 25, hold_s: float = 0.0) -> float:
    """Press at ``start``, move to ``end`` in ``steps`` (about 20 Hz, as a hand would), hold, release; returns the
    time (monotonic s) just before the release."""
    page.mouse.move(*start)
    time.sleep(0.3)
    page.mouse.down()
    for k in range(1, steps + 1):
        page.mouse.move(start[0] + (end[0] - start[0]) * k / steps, start[1] + (end[1] - start[1]) * k / steps)
        time.sleep(0.05)
    time.sleep(hold_s)
    released = time.monotonic()
    page.mouse.up()
    return released


class Recorder:
    """Messages a topic carried, with their receipt time (monotonic s), recorded from the observer node."""

    def __init__(self, stack: Stack, msg_type, topic: str) -> None:
        self.lock = threading.Lock()
        self.messages: list[tuple[float, object]] = []
        stack.node.create_subscription(msg_type, topic, self._on, 100)

    def _on(self, msg) -> None:
        with self.lock:
            self.messages.append((time.monotonic(), msg))

    def since(self, t: float) -> list:
        with self.lock:
            return [m for stamp, m in self.messages if stamp >= t]

    def last(self):
        with self.lock:
            return self.messages[-1][1] if self.messages else None


def is_zero(stamped: TwistStamped) -> bool:
    twist = stamped.twist
    return twist.linear.x == 0.0 and twist.linear.y == 0.0 and twist.angular.z == 0.0


def robot_pixels(path: Path, box: dict) -> tuple[int, int, int]:
    """(distinct colours, accent-orange pixels (the grippers), dark pixels (base, joints)) in the middle of the
    canvas, where the camera sees the robot: clear of the control panel (right) and the notices (top left)."""
    image = np.asarray(Image.open(path).convert("RGB"), dtype=int)
    x0, y0, w, h = box["x"], box["y"], box["width"], box["height"]
    view = image[int(y0 + 0.2 * h):int(y0 + 0.85 * h), int(x0 + 0.3 * w):int(x0 + 0.7 * w)]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    orange = (r > 170) & (g > 70) & (g < 180) & (b < 90) & (r - b > 110)
    dark = (r < 90) & (g < 90) & (b < 100) & (np.abs(r - g) < 20)
    colours = len(np.unique(view.reshape(-1, 3), axis=0))
    return colours, int(orange.sum()), int(dark.sum())


def drawn_robot(page, box: dict, path: Path, timeout_s: float) -> tuple[int, int, int]:
    """``robot_pixels`` of screenshots taken until one shows the robot drawn in full, or of the last one when
    ``timeout_s`` passes first. Software WebGL under load draws the scene late: a screenshot 3 s after the page was
    up once caught the meshes faded (light grey base, no orange gripper) and failed the test."""
    deadline = time.monotonic() + timeout_s
    while True:
        page.screenshot(path=path, timeout=SHOT_TIMEOUT_MS)
        shutil.copy(path, SHOT)
        colours, orange, dark = robot_pixels(path, box)
        if (colours > 200 and orange > 100 and dark > 3000) or time.monotonic() > deadline:
            return colours, orange, dark
        time.sleep(0.5)


def test_operator_page_shows_and_commands_the_robot(tmp_path):
    with Stack(tmp_path) as stack:
        stack.wait_for_commands(timeout=90.0)
        targets = Recorder(stack, PoseStamped, "/motion_target/target_pose_arm_left")
        twists = Recorder(stack, TwistStamped, "/motion_target/target_speed_chassis")
        odometry = Recorder(stack, Odometry, "/odom")
        stack.start_process("ui", "ui", "--config", str(stack.config_path), "--port", "0")
        url_pattern = re.compile(r"operator UI at (http://127\.0\.0\.1:\d+)")
        stack.wait_until(lambda: url_pattern.search(stack.log("ui")), 90.0,
                         "the UI's address in its log (ui.log: " + str(tmp_path / "ui.log") + ")")
        url = url_pattern.search(stack.log("ui")).group(1)
        stack.wait_until(lambda: stack.modes()["left_arm"] == "hold" and odometry.last() is not None, 30.0,
                 "the controller's status and odometry")

        with sync_playwright() as playwright:
            context = playwright.chromium.launch_persistent_context(
                str(tmp_path / "chromium-profile"), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
                viewport=VIEWPORT)
            foreign: list[str] = []

            def only_local(route):
                if route.request.url.startswith((url, url.replace("http", "ws"), "blob:", "data:")):
                    route.continue_()
                else:
                    foreign.append(route.request.url)
                    route.abort()

            context.route("**/*", only_local)
            errors: list[str] = []
            page = context.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.get_by_role("button", name="Free-drive left", exact=True).wait_for(timeout=60_000)
            page.get_by_text("mode: hold").first.wait_for(timeout=60_000)
            box = page.evaluate(LARGEST_CANVAS)

            # The robot is drawn.
            colours, orange, dark = drawn_robot(page, box, tmp_path / "ui.png", timeout_s=90.0)
            assert colours > 200, f"screenshot looks blank: {colours} distinct colours"
            assert orange > 100, f"no gripper drawn: {orange} accent-orange pixels"
            assert dark > 3000, f"no base drawn: {dark} dark pixels"

            # Drag the left gizmo's z arrow (the gripper's approach axis, forward in the ready pose) by 8 cm.
            base = odometry.last().pose.pose.position
            assert math.hypot(base.x, base.y) < 0.01, "the base moved before the test drove it"
            hand = stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"])
            axis = hand.rotation[:, 2]
            assert axis[0] > 0.8, f"the left gripper's z axis {axis} does not point forward: not the ready pose?"
            grab = hand.translation + 0.9 * HAND_GIZMO_SCALE_M * axis
            drag_m = 0.08
            before = time.monotonic()
            drag(page, project(grab, box), project(grab + drag_m * axis, box))
            expected = hand.translation + drag_m * axis
            sent = targets.since(before)
            assert len(sent) >= 3, f"the drag streamed {len(sent)} targets"
            last = sent[-1]
            assert last.header.frame_id == "base_link"
            target = np.array([last.pose.position.x, last.pose.position.y, last.pose.position.z])
            assert np.linalg.norm(target - hand.translation) > 0.05, f"the gizmo hardly moved: {target}"
            assert np.linalg.norm(target - expected) < 0.02, f"dragged to {target}, expected about {expected}"
            o = last.pose.orientation
            target_rotation = pin.Quaternion(o.w, o.x, o.y, o.z).matrix()
            # Synchronised on the hand's pose, the end state (the arm's "ik" mode is transient: it holds again once
            # there, and on a loaded machine that came before this thread looked).
            def reached() -> bool:
                now = stack.robot.frame_pose(stack.configuration(), GRIPPER_FRAMES["left_arm"])
                return (np.linalg.norm(now.translation - target) < 0.005
                        and np.linalg.norm(pin.log3(now.rotation.T @ target_rotation)) < 0.05)

            stack.wait_until(reached, 30.0, f"the simulated left hand at the dragged pose {target} (5 mm, 0.05 rad)")
            time.sleep(2.0)  # released: the target stays, so does the hand
            assert reached(), "the hand left the dragged pose after the release"

            # The free-drive button switches the mode; the page shows it.
            page.get_by_role("button", name="Free-drive left", exact=True).click()
            stack.wait_until(lambda: stack.modes()["left_arm"] == "free_drive", 15.0, "the left arm in free-drive")
            page.get_by_text("mode: free_drive").first.wait_for(timeout=15_000)
            page.get_by_role("button", name="Hold left", exact=True).click()
            stack.wait_until(lambda: stack.modes()["left_arm"] == "hold", 15.0, "the left arm holding again")

            # The base pad drives only while held: drag its x arrow 15 cm forward, hold 1 s, release.
            grab = np.array([PAD_HOME[0] + 0.9 * PAD_SCALE_M, PAD_HOME[1], PAD_HOME[2]])
            pressed = time.monotonic()
            # Few steps: while the base moves, software WebGL redraws the whole scene and each mouse event waits.
            released = drag(page, project(grab, box), project(grab + (0.15, 0.0, 0.0), box), steps=5, hold_s=1.0)
            held = [t for t in twists.since(pressed) if t.twist.linear.x > 0.05]
            assert held, "holding the pad sent no forward twist"
            stack.wait_until(lambda: any(is_zero(t) for t in twists.since(released)), 10.0,
                             "a zero twist after the release")
            time.sleep(1.5)
            after = twists.since(released)
            first_zero = next(i for i, t in enumerate(after) if is_zero(t))
            late = [(t.twist.linear.x, t.twist.linear.y, t.twist.angular.z) for t in after[first_zero:]
                    if not is_zero(t)]
            assert not late, f"twists went on after the pad's release stopped the base: {late}"
            moved = odometry.last().pose.pose.position.x
            assert moved > 0.05, f"the base moved {moved:.3f} m while the pad was held"
            stack.wait_until(lambda: abs(odometry.last().twist.twist.linear.x) < 0.01, 10.0, "the base at rest")

            page.screenshot(path=tmp_path / "ui_after.png", timeout=SHOT_TIMEOUT_MS)
            context.close()
        assert not foreign, f"the page fetched from outside its server: {foreign}"
        assert not errors, f"console errors: {errors}"
        log = stack.log("ui")
        assert "Traceback" not in log and "[ERROR]" not in log, log
