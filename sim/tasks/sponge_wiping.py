"""Sponge Wiping: pick up the sponge, wipe the white bowl clean, put the sponge in its tray.

Three stages with the primitives ``pick`` (as Stack-3's and Pick Sponge's), ``wipe`` and ``place``
(as Stack-3's). The sponge is Pick Sponge's flex. The bowl and the storage tray are fixed to the
table (mocap bodies, so their poses travel in snapshots). The bowl's inner floor carries a grid of
dirt markers (as robosuite's Wipe): a marker is wiped once it lies under the sponge's footprint
(within ``WIPE_MARGIN``) while the sponge touches the bowl with its bottom at most ``WIPE_DEPTH``
above the floor. Wiped markers stay wiped (tracker) and vanish from the images; the bowl is clean
when ``WIPE_FRACTION`` of them are.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from sim import geometry
from sim.physics import Physics
from sim.tasks.base import LIFT_CLEARANCE, Stage
from sim.tasks.pick_sponge import PickSponge, sponge_xml

BOWL_FLOOR_RADIUS = 0.065
BOWL_FLOOR_TOP = 0.008
BOWL_WALL_HEIGHT = 0.04
BOWL_WALL_TILT = 0.5  # rad outward from vertical
BOWL_WALL_SEGMENTS = 18
BOWL_FRICTION = "0.3 0.005 0.0001"  # glazed; the sponge and the pads bring their own (contact priority)
MARKER_SPACING = 0.015
MARKER_MAX_RADIUS = 0.04  # markers on the floor within this radius of the centre
# square stains: as 21 flat cylinders they made a 96 x 96 frame ~8x slower on a software renderer
MARKER_HALF = 0.006
WIPE_MARGIN = 0.002  # m beyond the sponge's footprint that still counts as under it
WIPE_DEPTH = 0.006
WIPE_FRACTION = 0.9
TRAY_INNER_HALF = 0.07
TRAY_WALL_HEIGHT = 0.03
TRAY_FLOOR_TOP = 0.006
TRAY_REST_TOLERANCE = 0.012  # sponge bottom this close to the tray floor counts as resting on it
BOWL_SPAWN = ((-0.12, 0.1), (0.12, 0.16))
TRAY_SPAWN = ((-0.12, -0.2), (0.12, -0.14))
SPONGE_SPAWN = ((-0.25, -0.08), (0.25, 0.06))
SPONGE_BOWL_CLEARANCE = 0.18  # m between the sponge's and the bowl's centres at spawn
SPONGE_TRAY_CLEARANCE = 0.14  # m (larger of |dx|, |dy|) between the sponge's and the tray's centres
TRAVEL_HEIGHT = 0.17
CONTROL_HZ = 10.0
SHOOTER_CONSECUTIVE_OK = 8

_CONTACT_XML = """
  <contact>
    <!-- the bowl and the tray stand on the table and never move: no contacts between them -->
    <exclude body1="world" body2="bowl"/>
    <exclude body1="world" body2="tray"/>
  </contact>
"""
_ASSETS_XML = """
    <material name="bowl" rgba="0.96 0.96 0.96 1" specular="0.4"/>
    <material name="tray" rgba="0.3 0.45 0.65 1"/>
"""


def marker_offsets() -> np.ndarray:
    """(n, 2) marker positions relative to the bowl centre: a square grid clipped to a disc."""
    k = int(MARKER_MAX_RADIUS // MARKER_SPACING)
    grid = np.array([(i * MARKER_SPACING, j * MARKER_SPACING) for i in range(-k, k + 1) for j in range(-k, k + 1)])
    return grid[np.hypot(grid[:, 0], grid[:, 1]) <= MARKER_MAX_RADIUS]


def _bowl_xml() -> str:
    r, top, h, tilt = BOWL_FLOOR_RADIUS, BOWL_FLOOR_TOP, BOWL_WALL_HEIGHT, BOWL_WALL_TILT
    half_len = h / (2 * math.cos(tilt))
    thick = 0.004
    seg_half = math.pi * (r + h * math.tan(tilt) / 2) / BOWL_WALL_SEGMENTS + 0.002
    walls = []
    for i in range(BOWL_WALL_SEGMENTS):
        a = 2 * math.pi * i / BOWL_WALL_SEGMENTS
        rad = r + thick + half_len * math.sin(tilt)
        # a box whose local z runs up the wall, tilted outward about the tangent
        quat = geometry.quat_mul(geometry.yaw_quat(a), np.array([math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0]))
        q = " ".join(f"{v:.5f}" for v in quat)
        walls.append(f'<geom name="bowl_wall{i}" type="box" pos="{rad * math.cos(a):.5f} {rad * math.sin(a):.5f} '
                     f'{top + half_len * math.cos(tilt):.5f}" quat="{q}" size="{thick} {seg_half:.5f} {half_len:.5f}" '
                     f'material="bowl" friction="{BOWL_FRICTION}"/>')
    markers = "".join(
        f'<site name="dirt{i}" type="box" pos="{x:.4f} {y:.4f} {top + 0.0003}" size="{MARKER_HALF} {MARKER_HALF} 0.0003" '
        f'rgba="0.45 0.3 0.15 1"/>' for i, (x, y) in enumerate(marker_offsets()))
    return f"""
    <body name="bowl" pos="0 0.13 0" mocap="true">
      <geom name="bowl_floor" type="cylinder" pos="0 0 {top / 2}" size="{r + thick} {top / 2}" material="bowl"
            friction="{BOWL_FRICTION}"/>
      {"".join(walls)}
      {markers}
    </body>"""


def _tray_xml() -> str:
    w, h, t, f = TRAY_INNER_HALF, TRAY_WALL_HEIGHT, 0.004, TRAY_FLOOR_TOP
    return f"""
    <body name="tray" pos="0 -0.17 0" mocap="true">
      <geom name="tray_floor" type="box" pos="0 0 {f / 2}" size="{w + t} {w + t} {f / 2}" material="tray"/>
      <geom name="tray_n" type="box" pos="0 {w + t / 2} {h / 2}" size="{w + t} {t / 2} {h / 2}" material="tray"/>
      <geom name="tray_s" type="box" pos="0 {-w - t / 2} {h / 2}" size="{w + t} {t / 2} {h / 2}" material="tray"/>
      <geom name="tray_e" type="box" pos="{w + t / 2} 0 {h / 2}" size="{t / 2} {w} {h / 2}" material="tray"/>
      <geom name="tray_w" type="box" pos="{-w - t / 2} 0 {h / 2}" size="{t / 2} {w} {h / 2}" material="tray"/>
    </body>"""


class SpongeWiping(PickSponge):
    name: ClassVar[str] = "sponge_wiping"
    instruction: ClassVar[str] = "pick up the sponge, wipe the white bowl clean, then put the sponge in the tray"
    time_limit_s: ClassVar[float] = 45.0  # control rate and the shooter's c are Pick Sponge's
    stages: ClassVar[tuple[Stage, ...]] = (
        Stage("pick_sponge", "pick", "pick up the sponge", "sponge"),
        Stage("wipe_bowl", "wipe", "wipe the inside of the white bowl with the sponge", "sponge", "bowl"),
        Stage("place_sponge_in_tray", "place", "place the sponge in the tray", "sponge", "tray"),
    )
    objects_names: ClassVar[tuple[str, ...]] = PickSponge.objects_names + (
        "bowl_x", "bowl_y", "tray_x", "tray_y", "wiped_fraction",
    )

    def mjcf(self) -> tuple[str, str]:
        return _ASSETS_XML, _bowl_xml() + _tray_xml() + sponge_xml()

    def extra_mjcf(self) -> str:
        return _CONTACT_XML

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        groups = super().contact_groups(physics)
        groups["bowl"] = physics.body_geoms(physics.body_id("bowl"))
        groups["tray"] = physics.body_geoms(physics.body_id("tray"))
        return groups

    def bind(self, physics: Physics) -> None:
        super().bind(physics)
        m = physics.model
        self._bowl_body, self._tray_body = m.body("bowl").id, m.body("tray").id
        self._bowl_mocap, self._tray_mocap = (int(m.body_mocapid[b]) for b in (self._bowl_body, self._tray_body))
        self._markers = np.array([m.site(f"dirt{i}").id for i in range(len(marker_offsets()))])
        self._marker_rgba = m.site_rgba[self._markers].copy()

    def initialize(self, rng: np.random.Generator) -> None:
        d = self.physics.data
        # the bowl and the tray are mocap bodies: fixed in place, their pose part of every snapshot
        d.mocap_pos[self._bowl_mocap, :2] = rng.uniform(*BOWL_SPAWN)
        d.mocap_pos[self._tray_mocap, :2] = rng.uniform(*TRAY_SPAWN)
        bowl, tray = d.mocap_pos[self._bowl_mocap, :2], d.mocap_pos[self._tray_mocap, :2]
        while True:  # the fingers must reach round the sponge without touching the bowl or the tray
            xy = rng.uniform(*SPONGE_SPAWN)
            if np.linalg.norm(xy - bowl) >= SPONGE_BOWL_CLEARANCE and np.abs(xy - tray).max() >= SPONGE_TRAY_CLEARANCE:
                break
        self.sponge.place(xy, rng.uniform(-np.pi, np.pi))
        self.spawn_gripper(rng)

    def objects_state(self) -> np.ndarray:
        bowl, tray = self.bowl_center(), self.tray_center()
        extra = [bowl[0], bowl[1], tray[0], tray[1], self.wiped_fraction()]
        return np.concatenate([super().objects_state(), extra]).astype(np.float32)

    # ------------------------------------------------------------ geometry
    def bowl_center(self) -> np.ndarray:
        """Centre of the bowl's floor (its top surface)."""
        return self.physics.data.xpos[self._bowl_body] + np.array([0.0, 0.0, BOWL_FLOOR_TOP])

    def tray_center(self) -> np.ndarray:
        return self.physics.data.xpos[self._tray_body] + np.array([0.0, 0.0, TRAY_FLOOR_TOP])

    def marker_positions(self) -> np.ndarray:
        return self.physics.data.site_xpos[self._markers]

    def wiped(self) -> np.ndarray:
        return np.asarray(self.tracker.get("wiped", [False] * len(self._markers)), dtype=bool)

    def wiped_fraction(self) -> float:
        return float(self.wiped().mean())

    def _update_wiping(self) -> None:
        """Mark the markers the sponge wipes in the current state (idempotent for a given state)."""
        if self.tracker.get("wiped") is None:
            self.tracker["wiped"] = [False] * len(self._markers)
        p = self.physics
        floor = self.bowl_center()[2]
        if p.touching(self.group["sponge"], self.group["bowl"]) and self.sponge.bottom() < floor + WIPE_DEPTH:
            axes = self.sponge.axes()[:2, :2]  # the sponge's length and width edges, in the plane
            half = np.linalg.norm(axes, axis=0) / 2 + WIPE_MARGIN
            rel = self.marker_positions()[:, :2] - self.sponge.center()[:2]
            local = rel @ (axes / np.maximum(np.linalg.norm(axes, axis=0), 1e-9))
            hit = (np.abs(local) < half).all(axis=1)
            if hit.any():
                self.tracker["wiped"] = (self.wiped() | hit).tolist()
        rgba = self._marker_rgba.copy()
        rgba[self.wiped(), 3] = 0.0
        p.model.site_rgba[self._markers] = rgba

    # ------------------------------------------------------------ predicates
    def lifted_in_hand(self, name: str = "sponge") -> bool:
        """Grasped, and either lifted clear of the table or held inside the bowl (being worked)."""
        if not self.physics.is_grasped(self.group[name]):
            return False
        return self.sponge.bottom() > LIFT_CLEARANCE or self.sponge_over_bowl()

    def sponge_over_bowl(self) -> bool:
        """The sponge's centre within the bowl's rim, its bottom no lower than the bowl's floor."""
        rel = self.sponge.center() - self.bowl_center()
        rim = BOWL_FLOOR_RADIUS + BOWL_WALL_HEIGHT * math.tan(BOWL_WALL_TILT)
        return math.hypot(rel[0], rel[1]) < rim and self.sponge.bottom() > self.bowl_center()[2] - 0.003

    def sponge_in_tray(self) -> bool:
        rel = self.sponge.center() - self.tray_center()
        if max(abs(rel[0]), abs(rel[1])) > TRAY_INNER_HALF:
            return False
        resting = self.sponge.bottom() - self.tray_center()[2] < TRAY_REST_TOLERANCE
        return resting and not self.physics.gripper_touching(self.group["sponge"])

    def stage_predicates(self) -> list[bool]:
        self._update_wiping()
        clean = self.wiped_fraction() >= WIPE_FRACTION - 1e-9
        in_tray = self.sponge_in_tray()
        # the sponge was picked if the bowl got wiped or the sponge got stored: cumulative predicates
        return [self.picked("sponge") or clean or in_tray, clean, in_tray]

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        c = self.tray_center()
        return c[:2], float(c[2]), None

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    def reset_task_tracker(self) -> None:
        super().reset_task_tracker()
        self.tracker["wiped"] = [False] * len(self._markers)
        self._update_wiping()

    def wipe_surface_height(self) -> float:
        """z of the bowl floor's top, where the sponge's bottom goes while wiping."""
        return float(self.bowl_center()[2])
