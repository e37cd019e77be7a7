"""Coffee: pour milk, pour coffee, add ice, stand a stirring stick in the cup (paper §5; 4 units).

Liquids are physical: each pitcher holds ``DROPS_PER_PITCHER`` small spheres ("drops") on free
joints, so their state is part of every snapshot. The pitchers are open boxes with a flat handle on
one side; the gripper holds a handle from behind with its fingers level (a mug held by its handle)
and pours by rolling its wrist about the finger axis, which tips the mouth sideways over the cup.
A pour is done once ``POUR_FRACTION`` of its drops lie in the cup and the pitcher has been put down
(released, or held upright on the table): the primitive ends with the pitcher back on the table.
Drops on the table are spills (``spilled`` failure events). The cup is fixed to the table (a
mocap body: its pose travels in snapshots); the ice cube goes in with the shared ``place``
primitive; the stick must end standing (near-vertical) in the cup, its lower end inside.

Frames: a pitcher's origin is its bottom centre; its handle sticks out along local -y, so pours go
over the +x or -x lip. The stick's long axis is its local z.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sim import geometry
from sim.physics import GRIPPER_BODY_GROUP, LEFT_PAD_GROUP, RIGHT_PAD_GROUP, Physics
from sim.scene import free_box_xml
from sim.tasks.base import MIN_GRASP_HEIGHT, Stage, Task, failure_event

CONTROL_HZ = 10.0
SHOOTER_CONSECUTIVE_OK = 16  # the paper's c on Coffee: its pours look done a while before they are

# cup: a ring of wall segments on a disc, fixed to the table
CUP_INNER_RADIUS = 0.042
CUP_WALL = 0.004
CUP_HEIGHT = 0.09  # rim above the table
CUP_FLOOR_TOP = 0.01  # thick enough that a falling drop cannot tunnel through
CUP_SEGMENTS = 12
CUP_SPAWN = ((-0.04, -0.03), (0.02, 0.03))

# pitchers
PITCHER_INNER_HALF = 0.022
PITCHER_WALL = 0.003
PITCHER_HEIGHT = 0.08
PITCHER_FLOOR_TOP = 0.005
PITCHER_MASS = 0.05
PITCHER_FRICTION = "0.4 0.01 0.0005"  # low enough that a shove slides it rather than tips it
HANDLE_HALF = (0.008, 0.0225, 0.015)  # thickness (x, between the jaws), reach out from the wall (y), height
HANDLE_Z = 0.05  # handle centre above the pitcher's bottom: the level fingers' palm clears the table
PITCHER_OFFSET_Y = (0.15, 0.19)  # |y| of a pitcher from the cup: milk on the -y side, coffee on +y
PITCHER_OFFSET_X = 0.03
PITCHER_SPAWN_YAW = 0.35  # about the handle-to-the-front (+x) pose
PITCHER_TIPPED = 1.0  # rad from upright: knocked over
PUT_DOWN_TILT = 0.3  # rad: a held pitcher this upright...
PUT_DOWN_HEIGHT = 0.015  # ...with its bottom this close to the table counts as put down

# drops
DROPS_PER_PITCHER = 10
DROP_RADIUS = 0.006
DROP_MASS = 0.003
# drops are frictionless (condim 1: one constraint row per contact, ~1.4x faster stepping) and undamped
# (free-joint damping on a body this light holds it on a slope); soft contacts let them settle
POUR_FRACTION = 0.8  # of a pitcher's drops in the cup: that pour succeeded
SPILL_HEIGHT = DROP_RADIUS + 0.003  # a drop's centre this low: it lies on the table
LIQUIDS = ("milk", "coffee")
LIQUID_RGBA = {"milk": "0.97 0.97 0.93 1", "coffee": "0.35 0.2 0.1 1"}
PITCHER_RGBA = {"milk": "0.55 0.7 0.9 1", "coffee": "0.85 0.45 0.3 1"}

# Collision bits: drops and the stick pass through each other (everything else uses MuJoCo's
# default 1/1, so both still collide with it): liquid does not hold a stick up, and a stick
# resting on a layer of frictionless spheres slid and fell across the cup (7 % of add_stick).
DROP_CONTYPE, DROP_CONAFFINITY = 4, 1 | 4
STICK_CONTYPE, STICK_CONAFFINITY = 2, 1 | 2
# ice and stick
ICE_HALF = 0.012
ICE_MASS = 0.012
ICE_SPAWN = ((-0.2, -0.12), (-0.14, -0.06))
STICK_HALF = (0.006, 0.006, 0.07)  # 1.2 cm square (the jaws cannot resolve thinner) x 14 cm
STICK_MASS = 0.008
STICK_SPAWN = ((-0.22, 0.04), (-0.17, 0.1))
STICK_SPAWN_YAW = 0.5  # about lying along x, pointing at the cup
STICK_MAX_TILT = 0.5  # rad from vertical: standing
ICE_PAD_CLEARANCE = 0.008  # the ice is let go this far above the cup's contents, so the pads stay clear

GRIPPER_SPAWN = ((-0.05, -0.05, 0.17), (0.05, 0.05, 0.24))
GRIPPER_SPAWN_YAW = 0.4
TRAVEL_HEIGHT = 0.2


def _pitcher_xml(liquid: str) -> str:
    a, t, h, f = PITCHER_INNER_HALF, PITCHER_WALL, PITCHER_HEIGHT, PITCHER_FLOOR_TOP
    hx, hy, hz = HANDLE_HALF
    wall_mass = PITCHER_MASS / 5
    # the walls stand on the floor slab, clear of the table: only the slab's 4 corners touch it
    wh = (h - f / 2) / 2
    wz = f / 2 + wh
    mat = f'material="{liquid}_pitcher" friction="{PITCHER_FRICTION}"'
    name = f"{liquid}_pitcher"
    return f"""
    <body name="{name}" pos="0 0 0">
      <freejoint name="{name}"/>
      <geom name="{name}_floor" type="box" pos="0 0 {f / 2}" size="{a + t} {a + t} {f / 2}" mass="{wall_mass}" {mat}/>
      <geom name="{name}_px" type="box" pos="{a + t / 2} 0 {wz}" size="{t / 2} {a + t} {wh}" mass="{wall_mass}" {mat}/>
      <geom name="{name}_nx" type="box" pos="{-a - t / 2} 0 {wz}" size="{t / 2} {a + t} {wh}" mass="{wall_mass}" {mat}/>
      <geom name="{name}_py" type="box" pos="0 {a + t / 2} {wz}" size="{a} {t / 2} {wh}" mass="{wall_mass}" {mat}/>
      <geom name="{name}_ny" type="box" pos="0 {-a - t / 2} {wz}" size="{a} {t / 2} {wh}" mass="{wall_mass}" {mat}/>
      <geom name="{name}_handle" type="box" pos="0 {-a - t - hy} {HANDLE_Z}" size="{hx} {hy} {hz}" mass="0.005" {mat}/>
      <site name="{name}_handle" pos="0 {-a - t - hy} {HANDLE_Z}" size="0.004" rgba="0 1 0 0" group="5"/>
      <site name="{name}_lip_px" pos="{a + t} 0 {h}" size="0.004" rgba="0 1 0 0" group="5"/>
      <site name="{name}_lip_nx" pos="{-a - t} 0 {h}" size="0.004" rgba="0 1 0 0" group="5"/>
    </body>"""


def _drops_xml(liquid: str) -> str:
    return "".join(f"""
    <body name="{liquid}{i}" pos="0 0 0">
      <joint name="{liquid}{i}" type="free"/>
      <geom name="{liquid}{i}" type="sphere" size="{DROP_RADIUS}" mass="{DROP_MASS}" material="{liquid}"
            condim="1" contype="{DROP_CONTYPE}" conaffinity="{DROP_CONAFFINITY}"/>
    </body>""" for i in range(DROPS_PER_PITCHER))


def _cup_xml() -> str:
    r, t = CUP_INNER_RADIUS, CUP_WALL
    mid = r + t / 2
    half_len = mid * math.tan(math.pi / CUP_SEGMENTS) + t / 2  # segments overlap at the corners: no gaps
    wall_half_h = (CUP_HEIGHT - CUP_FLOOR_TOP) / 2
    walls = []
    for i in range(CUP_SEGMENTS):
        a = 2 * math.pi * i / CUP_SEGMENTS
        walls.append(f'<geom name="cup_wall{i}" type="box" pos="{mid * math.cos(a):.5f} {mid * math.sin(a):.5f} '
                     f'{CUP_FLOOR_TOP + wall_half_h:.5f}" euler="0 0 {a:.5f}" size="{t / 2} {half_len:.5f} '
                     f'{wall_half_h:.5f}" material="cup"/>')
    return f"""
    <body name="cup" pos="0 0 0" mocap="true">
      <geom name="cup_floor" type="cylinder" pos="0 0 {CUP_FLOOR_TOP / 2}" size="{r + t} {CUP_FLOOR_TOP / 2}" material="cup"/>
      {"".join(walls)}
    </body>"""


_ICE_XML = free_box_xml("ice", ICE_HALF, ICE_MASS, 'material="ice" friction="0.5 0.01 0.0005" condim="4"',
                        pos=(0.0, 0.0, ICE_HALF))

_STICK_XML = free_box_xml("stick", STICK_HALF, STICK_MASS,
                          f'material="stick" friction="0.8 0.01 0.0005" condim="4" contype="{STICK_CONTYPE}" '
                          f'conaffinity="{STICK_CONAFFINITY}"', pos=(0.0, 0.0, 0.1))

_ASSETS_XML = "".join(
    f'<material name="{liquid}" rgba="{LIQUID_RGBA[liquid]}"/><material name="{liquid}_pitcher" '
    f'rgba="{PITCHER_RGBA[liquid]}"/>' for liquid in LIQUIDS
) + """
    <material name="cup" rgba="0.95 0.95 0.95 1" specular="0.4"/>
    <material name="ice" rgba="0.75 0.9 1 0.7" specular="0.9"/>
    <material name="stick" rgba="0.8 0.65 0.4 1"/>
"""


class Coffee(Task):
    name: ClassVar[str] = "coffee"
    instruction: ClassVar[str] = (
        "pour the milk into the cup, then the coffee, then add the ice cube, then stand the stirring stick in the cup"
    )
    time_limit_s: ClassVar[float] = 75.0
    control_hz: ClassVar[float] = CONTROL_HZ
    shooter_consecutive_ok: ClassVar[int] = SHOOTER_CONSECUTIVE_OK
    stages: ClassVar[tuple[Stage, ...]] = (
        Stage("pour_milk", "pour", "pour the milk from the blue pitcher into the cup and put the pitcher down",
              "milk_pitcher", "cup"),
        Stage("pour_coffee", "pour", "pour the coffee from the red pitcher into the cup and put the pitcher down",
              "coffee_pitcher", "cup"),
        Stage("add_ice", "place", "place the ice cube in the cup", "ice", "cup"),
        Stage("add_stick", "insert_stick", "stand the stirring stick upright in the cup", "stick", "cup"),
    )
    objects_names: ClassVar[tuple[str, ...]] = (
        ("cup_x", "cup_y")
        + tuple(f"{o}_{f}" for o in ("milk_pitcher", "coffee_pitcher", "ice", "stick")
                for f in ("x", "y", "z", "qw", "qx", "qy", "qz"))
        + tuple(f"{liquid}_{f}" for liquid in LIQUIDS for f in ("in_cup", "in_pitcher", "spilled"))
    )
    graspable: ClassVar[tuple[str, ...]] = ("ice", "stick")  # pitchers: see ``_pitcher_failures``
    grasp_targets: ClassVar[tuple[str, ...]] = ("ice", "stick", "milk_handle", "coffee_handle")
    pitchers: ClassVar[tuple[str, ...]] = ("milk_pitcher", "coffee_pitcher")

    def mjcf(self) -> tuple[str, str]:
        bodies = _cup_xml() + "".join(_pitcher_xml(q) + _drops_xml(q) for q in LIQUIDS) + _ICE_XML + _STICK_XML
        return _ASSETS_XML, bodies

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        m = physics.model
        groups = {n: physics.body_geoms(physics.body_id(n)) for n in ("cup", *self.pitchers, "ice", "stick")}
        for liquid in LIQUIDS:
            groups[liquid] = frozenset(m.geom(f"{liquid}{i}").id for i in range(DROPS_PER_PITCHER))
        return groups

    def bind(self, physics: Physics) -> None:
        super().bind(physics)
        m = physics.model
        self._cup_mocap = int(m.body_mocapid[m.body("cup").id])
        self._drop_bodies = {q: np.array([m.body(f"{q}{i}").id for i in range(DROPS_PER_PITCHER)]) for q in LIQUIDS}
        self._sites = {n: m.site(n).id for n in (
            *(f"{p}_{s}" for p in self.pitchers for s in ("handle", "lip_px", "lip_nx")),)}
        self._liquid_cache: tuple[float, dict[str, dict[str, np.ndarray]]] | None = None

    # ------------------------------------------------------------ reset
    def initialize(self, rng: np.random.Generator) -> None:
        p, d = self.physics, self.physics.data
        cup = rng.uniform(*CUP_SPAWN)
        d.mocap_pos[self._cup_mocap] = [cup[0], cup[1], 0.0]
        for liquid, side in zip(LIQUIDS, (-1.0, 1.0), strict=True):
            xy = cup + [rng.uniform(-PITCHER_OFFSET_X, PITCHER_OFFSET_X), side * rng.uniform(*PITCHER_OFFSET_Y)]
            yaw = np.pi / 2 + rng.uniform(-PITCHER_SPAWN_YAW, PITCHER_SPAWN_YAW)  # handle toward +x
            self.place_pitcher(liquid, xy, yaw, rng)
        p.set_free_body_pose("ice", np.array([*rng.uniform(*ICE_SPAWN), ICE_HALF]), geometry.yaw_quat(rng.uniform(-np.pi, np.pi)))
        self.place_stick_lying(rng.uniform(*STICK_SPAWN), rng.uniform(-STICK_SPAWN_YAW, STICK_SPAWN_YAW))
        low, high = GRIPPER_SPAWN
        yaw = rng.uniform(-GRIPPER_SPAWN_YAW, GRIPPER_SPAWN_YAW)
        p.set_gripper_pose(rng.uniform(low, high), geometry.yaw_quat(yaw), rng.uniform(0.06, 0.08))

    def place_pitcher(self, liquid: str, xy: np.ndarray, yaw: float, rng: np.random.Generator | None = None) -> None:
        """Stand ``liquid``'s pitcher at ``xy`` turned by ``yaw``, its drops inside (call ``forward`` after)."""
        p = self.physics
        quat = geometry.yaw_quat(yaw)
        p.set_free_body_pose(f"{liquid}_pitcher", np.array([xy[0], xy[1], 0.0]), quat)
        rot = geometry.quat_to_mat(quat)
        spacing = 2 * DROP_RADIUS + 0.0015
        for i in range(DROPS_PER_PITCHER):
            layer, k = divmod(i, 9)
            local = np.array([(k % 3 - 1) * spacing, (k // 3 - 1) * spacing,
                              PITCHER_FLOOR_TOP + DROP_RADIUS + 0.0005 + layer * (2 * DROP_RADIUS + 0.001)])
            if rng is not None:
                local[:2] += rng.uniform(-0.0007, 0.0007, size=2)
            p.set_free_body_pose(f"{liquid}{i}", rot @ local + [xy[0], xy[1], 0.0], np.array([1.0, 0, 0, 0]))

    def place_stick_lying(self, xy: np.ndarray, yaw: float) -> None:
        """Lay the stick flat on the table along direction ``yaw`` (call ``forward`` after)."""
        flat = geometry.quat_mul(geometry.yaw_quat(yaw), geometry.rotvec_to_quat(np.array([0.0, np.pi / 2, 0.0])))
        self.physics.set_free_body_pose("stick", np.array([xy[0], xy[1], STICK_HALF[0]]), flat)

    def objects_state(self) -> np.ndarray:
        d = self.physics.data
        parts = [self.cup_center()[:2]]
        for name in (*self.pitchers, "ice", "stick"):
            parts += [d.xpos[self.body(name)], d.xquat[self.body(name)]]
        stats = self.liquid_stats()
        parts.append([float(stats[q][k].mean()) for q in LIQUIDS for k in ("in_cup", "in_pitcher", "spilled")])
        return np.concatenate(parts).astype(np.float32)

    # ------------------------------------------------------------ geometry
    def cup_center(self) -> np.ndarray:
        """Centre of the cup's floor (its top surface)."""
        return self.physics.data.mocap_pos[self._cup_mocap] + np.array([0.0, 0.0, CUP_FLOOR_TOP])

    def rim_height(self) -> float:
        return float(self.physics.data.mocap_pos[self._cup_mocap][2]) + CUP_HEIGHT

    def in_cup(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which of ``points`` (n, 3) lie inside the cup: within its inner radius, below its rim."""
        rel = np.atleast_2d(points) - self.cup_center()
        radial = np.hypot(rel[:, 0], rel[:, 1])
        return (radial < CUP_INNER_RADIUS - margin) & (rel[:, 2] > -0.002) & (rel[:, 2] < CUP_HEIGHT - CUP_FLOOR_TOP)

    def site(self, name: str) -> np.ndarray:
        return self.physics.data.site_xpos[self._sites[name]]

    def drop_positions(self, liquid: str) -> np.ndarray:
        return self.physics.data.xpos[self._drop_bodies[liquid]]

    def in_pitcher(self, pitcher: str, points: np.ndarray) -> np.ndarray:
        d = self.physics.data
        b = self.body(pitcher)
        local = (points - d.xpos[b]) @ d.xmat[b].reshape(3, 3)
        inner = PITCHER_INNER_HALF + 0.001
        return (np.abs(local[:, 0]) < inner) & (np.abs(local[:, 1]) < inner) & (local[:, 2] > 0) & (
            local[:, 2] < PITCHER_HEIGHT)

    def liquid_stats(self) -> dict[str, dict[str, np.ndarray]]:
        """Per liquid, per drop: ``in_cup``, ``in_pitcher``, ``on_table`` now and ``spilled`` (ever on the table).

        Cached per sim time, so predicates, failures and observations share one computation.
        """
        now = float(self.physics.data.time)
        if self._liquid_cache is not None and self._liquid_cache[0] == now:
            return self._liquid_cache[1]
        out = {}
        spilled = self.tracker.get("spilled", {})
        for liquid in LIQUIDS:
            pos = self.drop_positions(liquid)
            cup = self.in_cup(pos)
            pitcher = self.in_pitcher(f"{liquid}_pitcher", pos)
            rel = pos[:, :2] - self.cup_center()[:2]
            under_cup = np.hypot(rel[:, 0], rel[:, 1]) < CUP_INNER_RADIUS + CUP_WALL
            # low, and not over a cup's or a pitcher's floor (a landing drop dips into those for a moment)
            table = (pos[:, 2] < SPILL_HEIGHT) & ~under_cup & ~pitcher
            out[liquid] = {"in_cup": cup, "in_pitcher": pitcher, "on_table": table,
                           "spilled": np.asarray(spilled.get(liquid, [False] * DROPS_PER_PITCHER), bool) | table}
        self._liquid_cache = (now, out)
        return out

    def pitcher_bottom_height(self, pitcher: str) -> float:
        """Lowest point of the pitcher's floor above the table (0 standing on it)."""
        d = self.physics.data
        b = self.body(pitcher)
        rot = d.xmat[b].reshape(3, 3)
        s = PITCHER_INNER_HALF + PITCHER_WALL
        corners = np.array([[sx * s, sy * s, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        return float((d.xpos[b] + corners @ rot.T)[:, 2].min())

    def stick_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower end, upper end) centres of the stick's end faces."""
        axis = geometry.quat_to_mat(self.object_quat("stick"))[:, 2] * STICK_HALF[2]
        c = self.object_position("stick")
        a, b = c - axis, c + axis
        return (a, b) if a[2] <= b[2] else (b, a)

    def contents_top(self) -> float:
        """Height of the highest drop or ice cube in the cup (its floor if empty)."""
        top = float(self.cup_center()[2])
        for liquid in LIQUIDS:
            pos = self.drop_positions(liquid)
            inside = self.in_cup(pos)
            if inside.any():
                top = max(top, float(pos[inside, 2].max()) + DROP_RADIUS)
        ice = self.object_position("ice")
        if self.in_cup(ice)[0] and not self.physics.is_grasped(self.group["ice"]):
            top = max(top, float(ice[2]) + ICE_HALF)
        return top

    # ------------------------------------------------------------ predicates
    def put_down(self, pitcher: str) -> bool:
        """Not held, or held upright with its bottom on the table: the pour is over."""
        if not self.physics.is_grasped(self.group[pitcher]):
            return True
        return self.tilt(pitcher) < PUT_DOWN_TILT and self.pitcher_bottom_height(pitcher) < PUT_DOWN_HEIGHT

    def poured(self, liquid: str) -> bool:
        need = math.ceil(POUR_FRACTION * DROPS_PER_PITCHER - 1e-9)
        return int(self.liquid_stats()[liquid]["in_cup"].sum()) >= need and self.put_down(f"{liquid}_pitcher")

    def ice_in_cup(self) -> bool:
        return bool(self.in_cup(self.object_position("ice"))[0]) and not self.physics.is_grasped(self.group["ice"])

    def stick_standing(self) -> bool:
        """The stick's lower end inside the cup, its axis within ``STICK_MAX_TILT`` of vertical, not held."""
        lower, _ = self.stick_ends()
        if not self.in_cup(lower)[0] or self.stick_tilt() > STICK_MAX_TILT:
            return False
        return not self.physics.is_grasped(self.group["stick"])

    def stick_tilt(self) -> float:
        t = self.tilt("stick")
        return min(t, math.pi - t)  # either end may be the lower one

    def stage_predicates(self) -> list[bool]:
        return [self.poured("milk"), self.poured("coffee"), self.ice_in_cup(), self.stick_standing()]

    # ------------------------------------------------------------ expert geometry
    def object_position(self, name: str) -> np.ndarray:
        if name.endswith("_handle"):
            return self.site(f"{name[: -len('_handle')]}_pitcher_handle")
        return super().object_position(name)

    def object_half_height(self, name: str) -> float:
        if name == "ice":
            return ICE_HALF
        if name == "stick":
            return STICK_HALF[2] if self.stick_tilt() < math.pi / 4 else STICK_HALF[0]
        return PITCHER_HEIGHT / 2

    def grasp_width(self, name: str) -> float:
        if name == "ice":
            return 2 * ICE_HALF
        if name == "stick":
            return 2 * STICK_HALF[0]
        return 2 * HANDLE_HALF[0]

    def grasp_height(self, name: str) -> float:
        return max(float(self.object_position(name)[2]) - 0.003, MIN_GRASP_HEIGHT)

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        """Over the cup's centre; the ice is let go just above the contents (it falls a few mm)."""
        return self.cup_center()[:2], self.contents_top() + ICE_PAD_CLEARANCE, None

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    # ------------------------------------------------------------ failures
    def reset_task_tracker(self) -> None:
        self._liquid_cache = None
        self.tracker["spilled"] = {q: [False] * DROPS_PER_PITCHER for q in LIQUIDS}
        self.tracker["pitcher_held"] = {p: False for p in self.pitchers}
        self.tracker["pitcher_upright"] = {p: self.tilt(p) < PITCHER_TIPPED for p in self.pitchers}
        self.tracker["pitcher_off_table"] = {p: False for p in self.pitchers}

    def task_failures(self, step: int) -> list[dict[str, Any]]:
        t = self.physics.data.time
        events = []
        stats = self.liquid_stats()
        for liquid in LIQUIDS:
            before = np.asarray(self.tracker["spilled"][liquid], bool)
            now = stats[liquid]["spilled"]
            new = int((now & ~before).sum())
            if new:
                events.append(failure_event("spilled", step, t, f"{new} drop(s) of {liquid} fell on the table "
                                                                f"({int(now.sum())} of {DROPS_PER_PITCHER} spilled)"))
            self.tracker["spilled"][liquid] = now.tolist()
        return events + self._pitcher_failures(step)

    def _pitcher_failures(self, step: int) -> list[dict[str, Any]]:
        """Drops and tip-overs of the pitchers (their own drops do not count as holding them up)."""
        p, tr, t = self.physics, self.tracker, self.physics.data.time
        events = []
        for name, liquid in zip(self.pitchers, LIQUIDS, strict=True):
            group = self.group[name]
            held = p.is_grasped(group)
            not_support = (self.group[liquid], LEFT_PAD_GROUP, RIGHT_PAD_GROUP, GRIPPER_BODY_GROUP, group)
            supported = any((a == group and b not in not_support) or (b == group and a not in not_support)
                            for a, b in p.contacts())
            if tr["pitcher_held"][name] and not held and not supported:
                events.append(failure_event("object_dropped", step, t, f"{name} slipped or was released in the air"))
            tr["pitcher_held"][name] = held
            # a held pitcher is tilted on purpose (and a grasp may flicker): judged only while let go
            if not held:
                upright = self.tilt(name) < PITCHER_TIPPED
                if tr["pitcher_upright"][name] and not upright:
                    events.append(failure_event("knocked_over", step, t, f"{name} tipped over"))
                tr["pitcher_upright"][name] = upright
            if self.object_position(name)[2] < -0.05 and not tr["pitcher_off_table"][name]:
                tr["pitcher_off_table"][name] = True
                events.append(failure_event("object_dropped", step, t, f"{name} fell off the table"))
        return events
