"""The 3D scene of the console: the robot as the controller reports it, zones, hands, trails.

World frame = the rig's inertial frame (docs/rig.md): x along the rail, y into the workspace, z up
out of the table; the robot lies in z = 0. Everything drawn comes from
:class:`controller.wire.protocol.ControllerState` (the inverse model's deformed links, control
points, the critical pair) or from the console's own hands; nothing here computes control.

Colours: link 1 grey, link 2 blue, link 3 orange; desired EE green, measured EE red, redefined
output magenta; zones from green (no hand near) to red (hand at the collision radius).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import viser

from controller.wire import protocol as P

LINK_COLOURS = ((120, 120, 120), (40, 90, 200), (230, 120, 30))
LINK_THICKNESS_M = (0.012, 0.012, 0.008)
Z_LINKS = 0.02  # links drawn slightly above the table so zones (z = 0) lie beneath them
HAND_RADIUS_DRAWN_M = 0.025
HAND_COLOUR = (235, 170, 120)
COLLISION_RADIUS_M = 0.05  # docs/rig.md: control point to hand closer than this is a collision
TRAIL_S = 10.0
# A trail keeps a point once one of its paths is TRAIL_STEP_M from the point kept before (its
# newest point follows the EE): each segment is a quad the browser draws every frame, and
# 3 x 600 of them took a bare viser page from 48 to 15 frames a second in software rendering
# (session 11); 3 mm is ~2 px in the top view
TRAIL_STEP_M = 3e-3
TRAIL_POINTS = 200  # per path, at most: at > 6 cm/s the trail is shorter than TRAIL_S
# A state that moves nothing drawn by DRAW_TOL_M is already on the screen, and is not drawn again:
# ~0.7 px in the top view (1.45 m above the table, ~1.4 m of table across ~900 px). The camera's
# EE noise (0.2 mm) stays below it, so a robot at rest costs the browser no frames.
DRAW_TOL_M = 1e-3
GRIPPER_ARM_M = 0.035  # the gripper box's half-diagonal: its yaw counts as its corners' motion
ZONE_SEGMENTS = 48  # a zone is drawn as its outline: a filled transparent disc per control
# point was the page's costliest element in a software-rendering browser (measured: a bare
# page's frame rate 37 -> 24 Hz with six discs, 30 Hz with six outlines)
TRAIL_EXPIRE_S = 1.0  # at rest, the trails lose their old points at this interval
CAMERA_PRESETS = {
    # name: (position, look_at, up) in the world frame [m]
    "top": ((0.62, 0.12, 1.45), (0.62, 0.12, 0.0), (0.0, 1.0, 0.0)),
    "oblique": ((0.55, -1.5, 1.5), (0.55, 0.2, 0.0), (0.0, 0.0, 1.0)),
}


def zone_colour(clearance_m: float, rho_m: float) -> tuple[int, int, int]:
    """Green at clearance >= rho, through yellow, to red at the collision radius."""
    if not math.isfinite(clearance_m) or rho_m <= COLLISION_RADIUS_M:
        return (60, 180, 75)
    s = min(1.0, max(0.0, (clearance_m - COLLISION_RADIUS_M) / (rho_m - COLLISION_RADIUS_M)))
    if s > 0.5:  # yellow -> green
        k = (s - 0.5) * 2.0
        return (int(240 - 180 * k), int(200 - 20 * k), int(40 + 35 * k))
    k = s * 2.0  # red -> yellow
    return (int(220 + 20 * k), int(40 + 160 * k), 40)


def drawn_signature(state: P.ControllerState) -> tuple[np.ndarray, tuple]:
    """What the scene draws of a state: positions [m] (the gripper's yaw as the motion of its
    corners), and the rest that is not continuous (counts, marker ids, the critical pair and its
    label, the zone radius). Two states whose positions differ by less than DRAW_TOL_M and whose
    rest is equal look the same."""
    parts = [np.asarray(line, dtype=float).ravel() for line in state.links[:3]]
    parts += [np.asarray(v, dtype=float).ravel() for v in (state.joints, state.control_points, state.hands)]
    parts.append(np.array([m[1:] for m in state.markers], dtype=float).ravel())
    y, e, u, m = state.y_desired, state.ee_measured, state.y_unavoided, state.y_model
    parts.append(np.array([y[0], y[1], e[0], e[1], u[0], u[1], m[0], m[1], GRIPPER_ARM_M * m[2]], dtype=float))
    parts.append(np.array([*state.q[:2], *state.ranges[:2]], dtype=float))
    rest = (
        tuple(len(line) for line in state.links[:3]),
        len(state.joints),
        len(state.control_points),
        len(state.hands),
        tuple(int(mk[0]) for mk in state.markers),
        tuple(state.critical_pair),
        f"{state.critical_distance_m * 100:.1f}" if state.critical_distance_m < 1e5 else "",
        state.zone_radius_m,
    )
    return np.concatenate(parts), rest


def zone_outline(rho_m: float) -> np.ndarray:
    """(ZONE_SEGMENTS, 2, 3) line segments of a circle of radius rho around the origin [m]."""
    a = np.linspace(0.0, 2.0 * np.pi, ZONE_SEGMENTS + 1)
    c = np.column_stack([rho_m * np.cos(a), rho_m * np.sin(a), np.zeros(a.size)])
    return np.stack([c[:-1], c[1:]], axis=1)


@dataclass
class HandItem:
    hand_id: int
    radius_m: float
    control: viser.TransformControlsHandle
    accepted: tuple[float, float]  # last position accepted (snapped back to for watchers)
    watcher_drag: bool = False  # a client without authority is dragging it right now


class Trails:
    """The last ``TRAIL_S`` seconds of the desired, unavoided desired and measured EE paths [m,
    world frame], a point every TRAIL_STEP_M of motion, at most ``maxlen`` a path."""

    def __init__(self, maxlen: int = TRAIL_POINTS) -> None:
        self.t: deque[float] = deque(maxlen=maxlen)
        self.paths: dict[str, deque[tuple[float, float]]] = {
            k: deque(maxlen=maxlen) for k in ("desired", "unavoided", "measured")
        }

    def add(self, t: float, state: P.ControllerState) -> None:
        new = {"desired": state.y_desired[:2], "unavoided": state.y_unavoided[:2], "measured": state.ee_measured[:2]}
        if len(self.t) >= 2 and all(
            math.dist(self.paths[k][-2], self.paths[k][-1]) < TRAIL_STEP_M for k in new
        ):  # the newest point is not yet TRAIL_STEP_M from the one kept before: it moves on
            self.t[-1] = t
            for k, p in new.items():
                self.paths[k][-1] = p
        else:
            self.t.append(t)
            for k, p in new.items():
                self.paths[k].append(p)
        self.expire(t)

    def expire(self, t: float) -> bool:
        """Drop the points older than TRAIL_S before ``t``; True if any went."""
        gone = False
        while self.t and t - self.t[0] > TRAIL_S:
            gone = True
            self.t.popleft()
            for p in self.paths.values():
                p.popleft()
        return gone

    def segments(self, name: str, z: float) -> np.ndarray:
        """(N - 1, 2, 3) line segments of a path."""
        pts = np.array(self.paths[name], dtype=float).reshape(-1, 2)
        if len(pts) < 2:
            pts = np.zeros((2, 2)) if len(pts) == 0 else np.vstack([pts, pts])
        p3 = np.column_stack([pts, np.full(len(pts), z)])
        return np.stack([p3[:-1], p3[1:]], axis=1)


class RobotScene:
    """Creates the scene nodes once, then :meth:`update` moves them to a new state."""

    def __init__(self, server, *, may_operate) -> None:
        self.server = server
        self.scene = server.scene
        self.may_operate = may_operate  # client_id -> bool
        self._lock = threading.Lock()
        sc = self.scene
        sc.set_up_direction("+z")
        sc.configure_fog(10.0, 100.0, enabled=False)  # a 1.5 m scene: distance fog only washes it out
        # no shadows: a flat robot on a table needs none, and each shadow cascade is one more
        # render pass of the whole scene per frame -- in a software-rendering browser (no GPU,
        # this project's 2-core target) the difference between drawing the state and not
        sc.configure_default_lights(True, cast_shadow=False)
        sc.configure_environment_map(None)
        pos, look, up = CAMERA_PRESETS["top"]
        server.initial_camera.position = pos
        server.initial_camera.look_at = look
        server.initial_camera.up = up
        sc.add_grid("/table", width=2.0, height=1.6, cell_size=0.1, position=(0.55, 0.15, -0.002))
        self.rail = sc.add_box("/rail", color=(70, 70, 70), dimensions=(1.2, 0.03, 0.01), position=(0.3, -0.04, 0.0))
        self.carriages = [
            sc.add_box(f"/slider_{n}", color=(90, 90, 90), dimensions=(0.08, 0.06, 0.03), position=(0.0, 0.0, 0.0))
            for n in ("a", "b")
        ]
        flat = np.zeros((2, 3))
        flat[1, 0] = 0.01
        self.links = [
            sc.add_spline_catmull_rom(
                f"/links/link{i + 1}", flat, color=LINK_COLOURS[i], thickness=LINK_THICKNESS_M[i], segments=64
            )
            for i in range(3)
        ]
        self.motor = sc.add_cylinder("/motor", radius=0.04, height=0.04, color=(40, 40, 40), position=(0, 0, Z_LINKS))
        self.gripper = sc.add_box("/gripper", color=(30, 30, 30), dimensions=(0.05, 0.05, 0.03))
        self.ee_desired = sc.add_icosphere("/ee/desired", radius=0.012, color=(40, 170, 60))
        self.ee_measured = sc.add_icosphere("/ee/measured", radius=0.012, color=(210, 40, 40))
        self.y_model = sc.add_icosphere("/ee/redefined_output", radius=0.010, color=(200, 40, 200))
        self.cps: list = []
        self.zones: list = []
        self.critical = sc.add_line_segments(
            "/critical/line", np.zeros((1, 2, 3)), colors=(220, 30, 30), thickness=0.004, visible=False
        )
        self.critical_label = sc.add_label("/critical/label", "", visible=False, anchor="bottom-left")
        self.markers: dict[int, viser.IcosphereHandle] = {}
        self.trails = Trails()
        self.trail_nodes = {
            "desired": sc.add_line_segments("/trails/desired", flat[None], colors=(40, 170, 60), thickness=0.003),
            "unavoided": sc.add_line_segments("/trails/unavoided", flat[None], colors=(150, 150, 150), thickness=0.002),
            "measured": sc.add_line_segments("/trails/measured", flat[None], colors=(210, 40, 40), thickness=0.003),
        }
        self.hands: dict[int, HandItem] = {}
        self.hand_spheres: dict[int, object] = {}
        self._next_hand = 1
        self._zone_rho = -1.0
        self._last_trail_draw = 0.0
        self._drawn: tuple[np.ndarray, tuple] | None = None  # drawn_signature of the state on screen

    # --- hands ------------------------------------------------------------------------------
    def add_hand(self, position: tuple[float, float] | np.ndarray, radius_m: float = 0.0) -> int:
        """A virtual hand the operator drags in the plane; returns its id."""
        with self._lock:
            hid = self._next_hand
            self._next_hand += 1
        ctl = self.scene.add_transform_controls(
            f"/hands/hand{hid}",
            scale=0.15,
            active_axes=(True, True, False),
            disable_rotations=True,
            depth_test=False,
            position=(position[0], position[1], Z_LINKS),
        )
        self.hand_spheres[hid] = self.scene.add_icosphere(
            f"/hands/hand{hid}/body", radius=max(radius_m, HAND_RADIUS_DRAWN_M), color=HAND_COLOUR
        )
        item = HandItem(hid, radius_m, ctl, (float(position[0]), float(position[1])))

        @ctl.on_update
        def _(event) -> None:
            if self.may_operate(event.client_id):
                item.accepted = (float(ctl.position[0]), float(ctl.position[1]))
                return
            item.watcher_drag = event.phase != "end"
            ctl.position = (*item.accepted, Z_LINKS)  # a watcher cannot move obstacles

        with self._lock:
            self.hands[hid] = item
        return hid

    def move_hand(self, hand_id: int, position: tuple[float, float] | np.ndarray) -> None:
        """Move a hand from code (scripted motion, tests): accepted as is."""
        item = self.hands[hand_id]
        item.accepted = (float(position[0]), float(position[1]))
        item.control.position = (*item.accepted, Z_LINKS)

    def remove_hand(self, hand_id: int) -> None:
        with self._lock:
            item = self.hands.pop(hand_id, None)
        if item is not None:
            item.control.remove()  # its body is a child node: removed with it
            self.hand_spheres.pop(hand_id, None)

    def hand_list(self) -> list[tuple[int, tuple[float, float], float]]:
        """(id, position, radius) of every hand as the scene holds it: an operator's drag or a
        move through the viser API counts; a watcher's drag does not (it is snapped back)."""
        with self._lock:
            items = list(self.hands.values())
        out = []
        for it in items:
            x, y = float(it.control.position[0]), float(it.control.position[1])
            if not it.watcher_drag and math.isfinite(x) and math.isfinite(y):
                it.accepted = (x, y)
            out.append((it.hand_id, it.accepted, it.radius_m))
        return out

    # --- the robot ----------------------------------------------------------------------------
    def on_screen(self, state: P.ControllerState) -> bool:
        """True if the screen already shows ``state``: nothing it draws moved by DRAW_TOL_M."""
        if self._drawn is None:
            return False
        pos, rest = drawn_signature(state)
        seen_pos, seen_rest = self._drawn
        return rest == seen_rest and pos.shape == seen_pos.shape and bool(np.all(np.abs(pos - seen_pos) < DRAW_TOL_M))

    def expire_trails(self, now: float) -> None:
        """At rest (no state drawn), the trails still lose their old points, once a TRAIL_EXPIRE_S."""
        if now - self._last_trail_draw > TRAIL_EXPIRE_S and self.trails.expire(now):
            self._last_trail_draw = now
            with self.server.atomic():
                for name, node in self.trail_nodes.items():
                    node.points = self.trails.segments(name, Z_LINKS - 0.005)

    def update(self, state: P.ControllerState, now: float | None = None) -> None:
        """Draw ``state`` (every node it moves)."""
        now = time.monotonic() if now is None else now
        self._drawn = drawn_signature(state)
        with self.server.atomic():
            for i, line in enumerate(state.links[:3]):
                pts = np.array(line, dtype=float)
                if len(pts) >= 2:
                    self.links[i].points = np.column_stack([pts, np.full(len(pts), Z_LINKS)])
            if len(state.joints) >= 5:
                (ax, ay), (bx, by), _o2, (mx, my), (ex, ey) = state.joints[:5]
                self.carriages[0].position = (ax, ay, 0.0)
                self.carriages[1].position = (bx, by, 0.0)
                self.motor.position = (mx, my, Z_LINKS)
                self.gripper.position = (ex, ey, Z_LINKS)
                self.gripper.wxyz = _yaw(state.y_model[2])
                ra, rb = state.ranges[0], state.ranges[1]
                lo, hi = ax - state.q[0] - ra - 0.05, bx - state.q[1] + rb + 0.05
                self.rail.position = ((lo + hi) / 2, -0.04, 0.0)
                self.rail.scale = ((hi - lo) / 1.2, 1.0, 1.0)
            self.ee_desired.position = (*state.y_desired[:2], Z_LINKS + 0.01)
            self.ee_measured.position = (*state.ee_measured[:2], Z_LINKS + 0.01)
            self.y_model.position = (*state.y_model[:2], Z_LINKS + 0.01)
            self._update_zones(state)
            self._update_critical(state)
            self._update_markers(state)
            self.trails.add(now, state)
            if now - self._last_trail_draw > 0.1:  # trails at 10 Hz: they change slowly
                self._last_trail_draw = now
                for name, node in self.trail_nodes.items():
                    node.points = self.trails.segments(name, Z_LINKS - 0.005)

    def _update_zones(self, state: P.ControllerState) -> None:
        sc = self.scene
        n = len(state.control_points)
        rho = state.zone_radius_m
        while len(self.cps) < n:
            i = len(self.cps)
            self.cps.append(sc.add_icosphere(f"/cps/cp{i}", radius=0.008, color=(20, 20, 20)))
            self.zones.append(
                sc.add_line_segments(
                    f"/zones/zone{i}", zone_outline(max(rho, 1e-3)), colors=(60, 180, 75), thickness=0.003
                )
            )
        hands = np.array([h[:2] for h in state.hands], dtype=float).reshape(-1, 2)
        hr = np.array([h[2] for h in state.hands], dtype=float)
        for i, (x, y) in enumerate(state.control_points):
            self.cps[i].position = (x, y, Z_LINKS + 0.005)
            z = self.zones[i]
            z.position = (x, y, 0.0)
            if rho != self._zone_rho:
                z.points = zone_outline(max(rho, 1e-3))
            d = float(np.min(np.hypot(hands[:, 0] - x, hands[:, 1] - y) - hr)) if len(hands) else math.inf
            z.colors = np.broadcast_to(np.array(zone_colour(d, rho), dtype=np.uint8), (ZONE_SEGMENTS, 2, 3))
        self._zone_rho = rho
        for i in range(n, len(self.cps)):
            self.cps[i].visible = False
            self.zones[i].visible = False

    def _update_critical(self, state: P.ControllerState) -> None:
        cp, hand = state.critical_pair
        ok = 0 <= cp < len(state.control_points) and 0 <= hand < len(state.hands) and state.critical_distance_m < 1e5
        self.critical.visible = ok
        self.critical_label.visible = ok
        if ok:
            a = (*state.control_points[cp], Z_LINKS + 0.01)
            b = (*state.hands[hand][:2], Z_LINKS + 0.01)
            self.critical.points = np.array([[a, b]], dtype=float)
            self.critical_label.position = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, Z_LINKS + 0.02)
            self.critical_label.text = f"d = {state.critical_distance_m * 100:.1f} cm"

    def _update_markers(self, state: P.ControllerState) -> None:
        seen = set()
        for hid, x, y in state.markers:
            seen.add(hid)
            if hid not in self.markers:  # drawn like a virtual hand, without the drag gizmo
                self.markers[hid] = self.scene.add_icosphere(
                    f"/markers/m{hid}", radius=HAND_RADIUS_DRAWN_M, color=HAND_COLOUR, opacity=0.6
                )
            self.markers[hid].position = (x, y, Z_LINKS + 0.02)
            self.markers[hid].visible = True
        for hid, node in self.markers.items():
            if hid not in seen:
                node.visible = False

    def set_camera(self, client, preset: str) -> None:
        pos, look, up = CAMERA_PRESETS[preset]
        with client.atomic():
            client.camera.up_direction = up
            client.camera.position = pos
            client.camera.look_at = look


def _yaw(theta: float) -> tuple[float, float, float, float]:
    return (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))
