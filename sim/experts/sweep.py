"""Sweeping experts: sweep one more block into the zone with the held broom; hang the broom on its hook.

Both hold the broom by its grip and aim points of the broom (the bristles' underside, the stock's
underside) rather than the gripper: each step they read where that point sits in the hand and turn
a goal for it into a gripper command, so a broom grasped off-centre or at an angle goes where it
should. A broom that is not held is picked up again first (the place expert's re-grasp, with the
``pick`` expert and the task's grasp hooks). Task hooks they use (``Sweeping``):
``block_positions``, ``blocks_in_zone``, ``in_zone``, ``zone_center``, ``cradle_position``,
``hook_position``, ``broom_held``, ``broom_hung``, ``broom_bottom``, ``broom_yaw``,
``blocks_needed``.
"""

from __future__ import annotations

import numpy as np

from sim import geometry
from sim.experts.base import _yaw_of
from sim.experts.pick_place import OPEN_MARGIN, RELEASE_STEPS, PlaceExpert
from sim.tasks.sweeping import (
    BLOCK_HALF,
    BOARD_HALF,
    BRISTLE_HALF,
    BRISTLE_Z,
    HANDLE_CENTER_X,
    HANDLE_HALF,
    HANG_YAW,
    PRONG_LENGTH,
    PRONG_RADIUS,
    PRONG_Y,
    PRONG_Z,
    STOCK_BOTTOM_Z,
    STOCK_HALF,
    TIP_HEIGHT,
    ZONE_HALF,
)

BRISTLE_POINT = np.array([0.0, 0.0, BRISTLE_Z - BRISTLE_HALF[2]])  # broom frame: middle of the bristles' underside
STOCK_POINT = np.array([0.0, 0.0, STOCK_BOTTOM_Z])  # broom frame: middle of the stock's underside
BLOCK_TOP = 2 * BLOCK_HALF
BLOCK_REACH = BLOCK_HALF * 1.5  # a block's half extent in any direction, whatever its yaw
SWEEP_CLEARANCE = 0.003  # m between the bristles and the table while pushing
HOVER_CLEARANCE = 0.022  # m between the bristles and the blocks' tops between strokes
STANDOFF = 0.015  # m behind a block where the bristles come down
FOOTPRINT_MARGIN = 0.006  # m kept between a block and the bristles coming down
GOAL_MARGIN = 0.035  # a stroke aims the block this far inside the zone's nearest edge
GOAL_SPREAD = 0.035  # std of the stroke goals' spread along that edge (blocks do not queue up)
ENTER_MARGIN = 0.02  # the block's centre this far inside the zone ends the stroke
LOST_LATERAL = BRISTLE_HALF[1] - 0.004  # a block this far off the stroke's line slipped off the bristles
BACK_OFF = 0.02  # m the bristles back away from a swept block before lifting
MAX_PUSH_STEPS = 90
TABLE_REACH = 0.33  # |x|, |y| of a stroke's start: the broom stays over the table
BOARD_CLEARANCE = 0.015  # m kept between the broom at a stroke's start and the hook's board
# the gripper's palm and wrist (within this of the TCP) stand higher than the prongs while sweeping
GRIPPER_REACH = 0.07
DEVIATIONS = (0.0, 0.5, -0.5, 1.0, -1.0)  # rad off the straight line to the zone, tried in this order
NUDGE = 0.06  # m a stroke off the straight line pushes its block before the next one is planned
RACK_CLEAR_BOTTOM = PRONG_Z + TIP_HEIGHT + 0.03  # the bristles this high pass over the prongs' tips
AT_HOOK_BOTTOM = PRONG_Z - 0.06  # the bristles above this, over the prongs: the broom is at the hook
PRONG_CLEARANCE = 0.015  # m kept (in plan) between the broom's outline and the prongs when below them
# the broom's outline in its own frame (x, y), sampled: the stock's rectangle and the handle's line
FOOTPRINT = np.array([(sx * STOCK_HALF[0], sy * STOCK_HALF[1]) for sx in (-1, 0, 1) for sy in (-1, -0.5, 0, 0.5, 1)]
                     + [(x, 0.0) for x in np.linspace(HANDLE_CENTER_X - HANDLE_HALF[0], HANDLE_CENTER_X + HANDLE_HALF[0], 5)])
HANG_GAP = 0.002  # m above the prongs where the stock is let go
HANG_PRE_OFFSET = 0.09  # m in front of the cradle (the hook's +x) where the hanging approach starts
HANG_ALIGN = 0.005  # m: the stock over the cradle this closely before it is lowered
HANG_YAW_ALIGN = 0.06  # rad
RETREAT_HEIGHT = 0.07


class _BroomExpert(PlaceExpert):
    """Shared: aim a point of the held broom; re-grasp it when it is not held."""

    def held(self) -> bool:
        return self.task.broom_held()

    def point(self, local: np.ndarray) -> np.ndarray:
        mat = geometry.quat_to_mat(self.task.object_quat("broom"))
        return self.task.object_position("broom") + mat @ local

    def aim(self, local: np.ndarray, target: np.ndarray, broom_yaw: float, slow: bool = False,
            width: float = 0.0) -> None:
        """Goal that brings the broom point ``local`` to ``target`` with the broom turned to ``broom_yaw``.

        The broom's pose in the hand is read now, so the command compensates a grasp off-centre or at
        an angle (and drifts in the hand).
        """
        p = self.task.physics
        psi = self.task.broom_yaw()
        rel = p.ee_pos() - self.point(local)
        c, s = np.cos(-psi), np.sin(-psi)
        rel_local = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        c, s = np.cos(broom_yaw), np.sin(broom_yaw)
        goal = np.array([target[0] + c * rel_local[0] - s * rel_local[1],
                         target[1] + s * rel_local[0] + c * rel_local[1], target[2] + rel[2]])
        gripper_yaw = broom_yaw + geometry.wrap_angle(_yaw_of(p.ee_quat()) - psi)
        yaw = self.cmd_yaw + geometry.wrap_angle(gripper_yaw - self.cmd_yaw)
        self.set_goal(goal, yaw, width, slow=slow)

    def rise_to(self, height: float) -> bool:
        """Straight up until the TCP is at ``height``; True once there."""
        self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(height, self.cmd_pos[2])]), width=0.0)
        return self.at_goal(track=False)

    def outline(self, centre: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(n, 2) points of the broom's outline with its head's middle at ``centre``, facing ``direction``."""
        normal = np.array([-direction[1], direction[0]])
        return centre + np.outer(FOOTPRINT[:, 0], direction) + np.outer(FOOTPRINT[:, 1], normal)

    def over_prongs(self, points: np.ndarray) -> bool:
        """Any of ``points`` over the hook's prongs (within ``PRONG_CLEARANCE``) or behind its board."""
        rel = points - self.task.hook_position()[:2]
        inside_x = rel[:, 0] < PRONG_LENGTH + PRONG_RADIUS + PRONG_CLEARANCE
        inside_y = np.abs(rel[:, 1]) < PRONG_Y + PRONG_RADIUS + PRONG_CLEARANCE
        return bool((inside_x & inside_y).any())

    def outline_now(self) -> np.ndarray:
        yaw = self.task.broom_yaw()
        return self.outline(self.point(BRISTLE_POINT)[:2], np.array([np.cos(yaw), np.sin(yaw)]))


class SweepExpert(_BroomExpert):
    """regrasp (if not held) -> carry (over a stroke's start) -> descend -> push -> back -> lift.

    Each stroke pushes the block nearest the zone straight toward a point just inside the zone's
    nearest edge; the bristles come down behind it, further back if another block lies under them.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.needed = self.task.blocks_needed(self.stage)
        self._target: int | None = None
        self._stroke: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # start, end, direction
        self._extra_standoff = 0.0

    def plan(self) -> None:
        task = self.task
        held = self.held()
        if self.phase == "" or (self.phase != "regrasp" and not held):
            self.set_phase("carry" if held else "regrasp")
        if self.phase == "regrasp":
            self._regrasp()  # hands over to "carry" once the broom is lifted
            return
        bottom = self.point(BRISTLE_POINT)[2]
        hover = BLOCK_TOP + HOVER_CLEARANCE
        done = int(task.blocks_in_zone().sum()) >= self.needed
        if self.phase == "carry" and done:
            self.set_phase("lift")
        if self.phase == "carry":
            self._carry(bottom, hover)
        if self.phase == "descend":
            start, _, direction = self._stroke
            goal = np.array([start[0], start[1], SWEEP_CLEARANCE]) + self.noise("sweep_z", self.style.fine_noise) * [0, 0, 0.5]
            self.aim(BRISTLE_POINT, goal, float(np.arctan2(direction[1], direction[0])), slow=True)
            if self._landed_on_a_block(bottom):
                self._extra_standoff += 2 * BLOCK_REACH
                self.set_phase("lift")
            elif self.at_goal(track=False) and (bottom < SWEEP_CLEARANCE + 0.004 or self.phase_steps > 15):
                self.set_phase("push")
        if self.phase == "push":
            self._push()
        if self.phase == "back":
            _, _, direction = self._stroke
            if "back_from" not in self._noise:
                self._noise["back_from"] = self.point(BRISTLE_POINT)[:2] - direction * BACK_OFF
            back = self._noise["back_from"]
            self.aim(BRISTLE_POINT, np.array([back[0], back[1], SWEEP_CLEARANCE]),
                     float(np.arctan2(direction[1], direction[0])), slow=True)
            if self.at_goal(track=False):
                self.set_phase("lift")
        if self.phase == "lift":
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], self.cmd_pos[2] + (hover - bottom)]), width=0.0)
            if bottom >= hover - 0.005 and not done:
                self._target, self._stroke = None, None
                self.set_phase("carry")
            elif bottom >= hover - 0.005:
                self.set_goal(self.cmd_pos, width=0.0)

    # ------------------------------------------------------------ phases
    def _carry(self, bottom: float, hover: float) -> None:
        """Over the stroke's start at hover height (at travel height near the hook), turned to push."""
        task = self.task
        if self._target is None or self._target[0] not in self._loose_blocks():
            self._target = self._choose_target()
            self._extra_standoff = 0.0
        if self._target is None:  # nothing left to sweep (blocks off the table): wait above the table
            self.set_goal(self.cmd_pos, width=0.0)
            return
        self._stroke = self._plan_stroke(*self._target)
        start, _, direction = self._stroke
        yaw = float(np.arctan2(direction[1], direction[0]))
        over = self.over_prongs(self.outline_now())
        if over and AT_HOOK_BOTTOM < bottom < RACK_CLEAR_BOTTOM:
            # at the hook (just taken off it): straight up over the tips before any sideways move
            self.rise_to(self.cmd_pos[2] + RACK_CLEAR_BOTTOM + 0.01 - bottom)
            return
        # over the prongs the broom keeps its height; clear of them, it sinks to hover over the blocks
        height = max(bottom, hover) if over else hover
        self.aim(BRISTLE_POINT, np.array([start[0], start[1], height]), yaw)
        if np.linalg.norm(self.point(BRISTLE_POINT)[:2] - start) < 0.012 and self.at_goal():
            if abs(geometry.wrap_angle(task.broom_yaw() - yaw)) < 0.1:
                self.set_phase("descend")

    def _push(self) -> None:
        task = self.task
        start, end, direction = self._stroke
        yaw = float(np.arctan2(direction[1], direction[0]))
        block = task.block_positions()[self._target[0], :2]
        bristles = self.point(BRISTLE_POINT)[:2]
        normal = np.array([-direction[1], direction[0]])
        lateral = float((block - bristles) @ normal)
        self.aim(BRISTLE_POINT, np.array([end[0], end[1], SWEEP_CLEARANCE]), yaw, slow=True)
        entered = bool(task.in_zone(block, ENTER_MARGIN))
        if entered or abs(lateral) > LOST_LATERAL or self.phase_steps > MAX_PUSH_STEPS:
            self.set_phase("back")
        elif self.at_goal(track=False) and self.phase_steps > 3:
            self.set_phase("back")  # the stroke ran out before the block got in: a new stroke

    # ------------------------------------------------------------ strokes
    def _loose_blocks(self) -> list[int]:
        pos = self.task.block_positions()
        in_zone = self.task.blocks_in_zone()
        return [i for i in range(len(pos)) if not in_zone[i] and -0.01 < pos[i, 2] < BLOCK_HALF + 0.01]

    def _choose_target(self) -> tuple[int, float] | None:
        """(block, deviation) of the next stroke; None if no block is left to sweep.

        The loose block nearest the zone whose straight stroke fits (see ``_stroke_fits``); failing
        that, the nearest one with a stroke off the straight line that fits, which nudges it clear.
        """
        task = self.task
        loose = self._loose_blocks()
        if not loose:
            return None
        pos = task.block_positions()[:, :2]
        half = np.array(ZONE_HALF)
        gap = [float(np.linalg.norm(np.maximum(np.abs(pos[i] - task.zone_center()) - half, 0.0))) for i in loose]
        order = [loose[k] for k in np.argsort(gap)]
        # one block per stroke where possible: a stroke sweeping two in at once skips a stage
        for deviation in DEVIATIONS:
            for alone in (True, False):
                for i in order:
                    stroke = self._plan_stroke(i, deviation)
                    if self._stroke_fits(stroke) and (not alone or not self._pushes_others(i, stroke, loose)):
                        return i, deviation
        return order[0], 0.0

    def _pushes_others(self, target: int, stroke: tuple[np.ndarray, np.ndarray, np.ndarray], loose: list[int]) -> bool:
        """Another loose block lies in the corridor the bristles sweep from the stroke's start to its end."""
        start, end, direction = stroke
        normal = np.array([-direction[1], direction[0]])
        rel = self.task.block_positions()[[i for i in loose if i != target], :2] - start
        if not len(rel):
            return False
        u, v = rel @ direction, rel @ normal
        length = float((end - start) @ direction) + BRISTLE_HALF[0] + BLOCK_REACH
        return bool(((u > -BRISTLE_HALF[0]) & (u < length) & (np.abs(v) < BRISTLE_HALF[1] + BLOCK_REACH)).any())

    def _plan_stroke(self, target: int, deviation: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start, end, direction) of the bristles' middle for pushing ``target`` toward the zone.

        ``deviation`` turns the stroke off the straight line to the zone; such a stroke only nudges
        its block ``NUDGE`` along.
        """
        task = self.task
        pos = task.block_positions()
        block = pos[target, :2]
        centre = task.zone_center()
        inner = np.array(ZONE_HALF) - GOAL_MARGIN
        goal = centre + np.clip(block - centre, -inner, inner)
        direction = _unit(goal - block)
        normal = np.array([-direction[1], direction[0]])
        goal = centre + np.clip(goal + normal * self.noise(f"spread{target}", GOAL_SPREAD, 1)[0] - centre, -inner, inner)
        direction = _unit(goal - block)
        if deviation:
            c, s = np.cos(deviation), np.sin(deviation)
            direction = np.array([c * direction[0] - s * direction[1], s * direction[0] + c * direction[1]])
        normal = np.array([-direction[1], direction[0]])
        behind = BLOCK_HALF + BRISTLE_HALF[0] + STANDOFF + abs(self.noise(f"standoff{target}", 0.004, 1)[0])
        start = block - direction * (behind + self._extra_standoff)
        # another block under the bristles coming down: start behind it (the stroke pushes both)
        others = [i for i in range(len(pos)) if i != target and pos[i, 2] < BLOCK_HALF + 0.01]
        reach_u, reach_v = BRISTLE_HALF[0] + BLOCK_REACH + FOOTPRINT_MARGIN, BRISTLE_HALF[1] + BLOCK_REACH + FOOTPRINT_MARGIN
        for _ in range(3):
            rel = pos[others, :2] - start
            u, v = rel @ direction, rel @ normal
            hit = (np.abs(u) < reach_u) & (np.abs(v) < reach_v)
            if not hit.any():
                break
            start = start - direction * (float(np.max(u[hit])) + reach_u + 0.003)
        end = goal - direction * (BLOCK_HALF + BRISTLE_HALF[0])
        if deviation:
            end = block + direction * (NUDGE - BLOCK_HALF - BRISTLE_HALF[0])
        return start, end, direction

    def _stroke_fits(self, stroke: tuple[np.ndarray, np.ndarray, np.ndarray]) -> bool:
        """At the stroke's start the broom is over the table, clear of the hook's board and prongs (it
        comes down there), and the gripper (taller than the prongs' height while sweeping) is not under
        the prongs."""
        start, _, direction = stroke
        points = self.outline(start, direction)
        hook = self.task.hook_position()
        if np.abs(points).max() > TABLE_REACH + STOCK_HALF[1] or self.over_prongs(points):
            return False
        behind = points[:, 0] < hook[0] + BOARD_CLEARANCE
        if (behind & (np.abs(points[:, 1] - hook[1]) < BOARD_HALF[1] + BOARD_CLEARANCE)).any():
            return False
        under_x = start[0] - (hook[0] + PRONG_LENGTH)
        under_y = abs(start[1] - hook[1]) - PRONG_Y
        if float(np.hypot(max(under_x, 0.0), max(under_y, 0.0))) < GRIPPER_REACH:
            return False
        return bool(np.abs(start).max() < TABLE_REACH)

    def _landed_on_a_block(self, bottom: float) -> bool:
        p, task = self.task.physics, self.task
        broom = task.group["broom"]
        touching = any(p.touching(broom, task.group[b]) for b in task.blocks)
        return touching and bottom > BLOCK_TOP - 0.01

    def done(self) -> bool:
        task = self.task
        if int(task.blocks_in_zone().sum()) < self.needed:
            return False
        return not self.held() or self.point(BRISTLE_POINT)[2] > BLOCK_TOP + 0.01


class HangExpert(_BroomExpert):
    """regrasp (if not held) -> carry (rise, then in front of the hook) -> approach -> lower -> release -> retreat."""

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        held, hung = self.held(), task.broom_hung()
        if self.phase in ("release", "retreat") and not held and not hung and self._released_long_ago():
            self.set_phase("regrasp")  # it fell off the prongs: start over
        elif self.phase in ("", "regrasp") and hung:
            self.set_phase("retreat")
        elif self.phase == "":
            self.set_phase("carry" if held else "regrasp")
        elif self.phase in ("carry", "approach", "lower") and not held:
            self.set_phase("regrasp")
        if self.phase == "regrasp":
            self._regrasp()
            return
        cradle = task.cradle_position()
        stock = self.point(STOCK_POINT)
        travel_stock_z = PRONG_Z + TIP_HEIGHT + 0.05
        if self.phase == "carry":
            if stock[2] < travel_stock_z - 0.01:
                self.rise_to(self.cmd_pos[2] + (travel_stock_z - stock[2]))  # straight up, then across
            else:
                # the prongs point along +x (the hook is not turned): come in over their tips
                pre = cradle[:2] + np.array([HANG_PRE_OFFSET, 0.0]) + self.noise("pre", self.style.waypoint_noise, 2)
                self.aim(STOCK_POINT, np.array([pre[0], pre[1], travel_stock_z]), HANG_YAW)
                if self.at_goal() and self._yaw_error() < 0.1:
                    self.set_phase("approach")
        if self.phase == "approach":
            goal = np.array([cradle[0], cradle[1], travel_stock_z]) + self.noise("over", self.style.fine_noise) * [1, 1, 0]
            self.aim(STOCK_POINT, goal, HANG_YAW, slow=True)
            aligned = np.linalg.norm(stock[:2] - cradle[:2]) < HANG_ALIGN and self._yaw_error() < HANG_YAW_ALIGN
            if self.at_goal() and aligned:
                self.set_phase("lower")
        if self.phase == "lower":
            goal = np.array([cradle[0], cradle[1], cradle[2] + HANG_GAP])
            self.aim(STOCK_POINT, goal, HANG_YAW, slow=True)
            on_hook = p.touching(task.group["broom"], task.group["hook"])
            if on_hook and stock[2] > cradle[2] + 0.008:
                self.set_phase("approach")  # came down on a tip or a prong's side: line up again
            elif (on_hook and self.phase_steps > 2) or stock[2] <= cradle[2] + HANG_GAP + 0.001:
                self.set_phase("release")
            elif self.at_goal(track=False) and self.phase_steps > 40:
                self.set_phase("release")
        if self.phase == "release":
            self.set_goal(self.cmd_pos, width=task.grasp_width("broom") + OPEN_MARGIN)
            if self.phase_steps >= RELEASE_STEPS:
                self.set_phase("retreat")
        if self.phase == "retreat":
            up = task.object_position("broom")[2] + RETREAT_HEIGHT
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(up, self.cmd_pos[2])]),
                          width=task.grasp_width("broom") + OPEN_MARGIN)

    def _yaw_error(self) -> float:
        return abs(geometry.wrap_angle(self.task.broom_yaw() - HANG_YAW))

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        if not task.broom_hung():
            return False
        return not p.gripper_touching(task.group["broom"]) and p.ee_pos()[2] > task.object_position("broom")[2] + 0.03


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])
