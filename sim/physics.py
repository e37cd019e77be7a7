"""Thin, allocation-light wrapper over one MuJoCo model/data pair: gripper control, contacts, snapshots.

Everything a task predicate or an expert needs to read from the simulation goes through here, so
the name -> id look-ups happen once at construction and the per-step cost stays small.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from sim import geometry
from sim.spec import MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, MAX_WIDTH

# The mocap target moves in up to this many straight segments per control period: smooth enough for
# the weld to track, few enough Python calls that Env.step stays close to raw mj_step throughput.
MAX_INTERPOLATION_SEGMENTS = 5
MAX_TRACKING_LEAD = 0.02  # m the position target may run ahead of the gripper
SNAPSHOT_VERSION = 1
WORLD_GROUP, LEFT_PAD_GROUP, RIGHT_PAD_GROUP, GRIPPER_BODY_GROUP, FIRST_TASK_GROUP = 0, 1, 2, 3, 4


class Physics:
    """One scene's model and data plus cached ids for the gripper.

    ``substeps`` physics steps make one control period (``control_dt = substeps * timestep``).
    """

    def __init__(self, xml: str, substeps: int) -> None:
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.substeps = substeps
        self.segments = max(k for k in range(1, MAX_INTERPOLATION_SEGMENTS + 1) if substeps % k == 0)
        self.control_dt = substeps * self.model.opt.timestep
        m = self.model
        self.gripper_body = m.body("gripper").id
        self.mocap_id = int(m.body_mocapid[m.body("ee_target").id])
        self.tcp_site = m.site("tcp").id
        self.finger_qpos = [m.jnt_qposadr[m.joint(n).id] for n in ("left_finger", "right_finger")]
        self.left_pad = m.geom("left_pad").id
        self.right_pad = m.geom("right_pad").id
        self.gripper_geoms = frozenset(
            g for g in range(m.ngeom) if self._is_gripper_body(int(m.geom_bodyid[g]))
        )
        self.table_geom = m.geom("table").id
        self.last_width_command = MAX_WIDTH
        # when a list, apply_control appends (mocap_pos, mocap_quat, ctrl, nstep) per segment (benchmarks)
        self.segment_log: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] | None = None
        self.register_groups({})

    def _is_gripper_body(self, body: int) -> bool:
        while body > 0:
            if body == self.gripper_body:
                return True
            body = int(self.model.body_parentid[body])
        return False

    # ----------------------------------------------------------------- reading state
    def body_id(self, name: str) -> int:
        return self.model.body(name).id

    def body_geoms(self, body: int) -> frozenset[int]:
        return frozenset(np.flatnonzero(self.model.geom_bodyid == body).tolist())

    def ee_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.tcp_site].copy()

    def ee_quat(self) -> np.ndarray:
        return self.data.xquat[self.gripper_body].copy()

    def ee_rotvec(self) -> np.ndarray:
        return geometry.quat_to_rotvec(self.data.xquat[self.gripper_body])

    def width(self) -> float:
        q = self.data.qpos
        return float(q[self.finger_qpos[0]] + q[self.finger_qpos[1]])

    def contact_pairs(self) -> np.ndarray:
        """(ncon, 2) geom ids of the active contacts (a view; do not keep across steps)."""
        return self.data.contact.geom[: self.data.ncon]

    def flex_key(self, flex: int) -> int:
        """Stand-in "geom id" of flex ``flex`` in a contact group (flex contacts carry geom id -1)."""
        return self.model.ngeom + flex

    def register_groups(self, groups: dict[str, frozenset[int]]) -> None:
        """Name sets of geoms (one per task object) so contacts can be summarised per object.

        Group ids: 0 the world (table, cabinet, anything unnamed), 1 left pad, 2 right pad, 3 the rest
        of the gripper, then the task's groups in insertion order (see ``group_id``). A deformable
        (flex) object joins a group as ``flex_key(flex_id)``.
        """
        owner = np.zeros(self.model.ngeom + self.model.nflex, dtype=np.int64)
        owner[list(self.gripper_geoms)] = GRIPPER_BODY_GROUP
        owner[self.left_pad] = LEFT_PAD_GROUP
        owner[self.right_pad] = RIGHT_PAD_GROUP
        self.group_ids = {"world": WORLD_GROUP, "left_pad": LEFT_PAD_GROUP, "right_pad": RIGHT_PAD_GROUP,
                          "gripper": GRIPPER_BODY_GROUP}
        for i, (name, geoms) in enumerate(groups.items(), start=FIRST_TASK_GROUP):
            owner[list(geoms)] = i
            self.group_ids[name] = i
        self._geom_owner = owner
        self._contacts_valid = False

    def group_id(self, name: str) -> int:
        return self.group_ids[name]

    def contacts(self) -> frozenset[tuple[int, int]]:
        """Set of touching group pairs ``(low, high)``, computed once per state change."""
        if not self._contacts_valid:
            ids = self.contact_pairs()
            if self.model.nflex:  # a flex side of a contact has geom -1 and its flex id in contact.flex
                flex = self.data.contact.flex[: self.data.ncon]
                ids = np.where(ids < 0, self.model.ngeom + flex, ids)
            pairs = self._geom_owner[ids]
            pairs.sort(axis=1)
            self._contact_set = frozenset(map(tuple, pairs.tolist()))
            self._contacts_valid = True
        return self._contact_set

    def touching(self, a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in self.contacts()

    def supported(self, group: int) -> bool:
        """``group`` touches something other than the gripper (the table, the world, another object)."""
        for a, b in self.contacts():
            other = b if a == group else a if b == group else None
            if other is not None and other != group and (other == WORLD_GROUP or other >= FIRST_TASK_GROUP):
                return True
        return False

    def pad_contacts(self, group: int) -> tuple[bool, bool]:
        """Whether the left / right pad touches ``group``."""
        c = self.contacts()
        return (LEFT_PAD_GROUP, group) in c, (RIGHT_PAD_GROUP, group) in c

    def any_pad_contact(self) -> tuple[bool, bool]:
        left = right = False
        for a, b in self.contacts():
            left = left or LEFT_PAD_GROUP in (a, b) and a != b
            right = right or RIGHT_PAD_GROUP in (a, b) and a != b
        return left, right

    def is_grasped(self, group: int) -> bool:
        """Both pads touch the object: MimicGen's notion of "grasped"."""
        c = self.contacts()
        return (LEFT_PAD_GROUP, group) in c and (RIGHT_PAD_GROUP, group) in c

    def gripper_touching(self, group: int) -> bool:
        c = self.contacts()
        return any((g, group) in c for g in (LEFT_PAD_GROUP, RIGHT_PAD_GROUP, GRIPPER_BODY_GROUP))

    # ----------------------------------------------------------------- control
    def set_gripper_pose(self, pos: np.ndarray, quat: np.ndarray, width: float) -> None:
        """Teleport gripper and target (used while building initial states, never during an episode)."""
        d = self.data
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.gripper_body]]
        tcp_offset = self.model.site_pos[self.tcp_site]  # TCP sits at the gripper origin
        d.qpos[adr : adr + 3] = np.asarray(pos) - tcp_offset
        d.qpos[adr + 3 : adr + 7] = quat
        d.mocap_pos[self.mocap_id] = pos
        d.mocap_quat[self.mocap_id] = quat
        for adr_f in self.finger_qpos:
            d.qpos[adr_f] = width / 2
        d.ctrl[:2] = width / 2
        self.last_width_command = float(width)

    def apply_control(self, pos: np.ndarray, quat: np.ndarray, width: float) -> None:
        """Run one control period toward the pose target, speed-limited, with the fingers at ``width``."""
        m, d = self.model, self.data
        p0 = d.mocap_pos[self.mocap_id].copy()
        q0 = d.mocap_quat[self.mocap_id].copy()
        delta = np.asarray(pos, dtype=np.float64) - p0
        dist = math.sqrt(delta @ delta)
        max_dist = MAX_LINEAR_SPEED * self.control_dt
        if dist > max_dist:
            delta *= max_dist / dist
        angle = geometry.quat_angle(q0, quat)
        max_angle = MAX_ANGULAR_SPEED * self.control_dt
        rot_fraction = 1.0 if angle <= max_angle else max_angle / angle
        rotating = angle > 1e-6
        d.ctrl[0] = d.ctrl[1] = width / 2
        self.last_width_command = float(width)
        chunk = self.substeps // self.segments
        ee = d.xpos[self.gripper_body]  # a live view: the TCP is the gripper body's origin
        for k in range(1, self.segments + 1):
            t = k / self.segments
            target = p0 + t * delta
            # Bounded tracking error, as in a compliant arm controller: a blocked gripper pushes with
            # bounded force instead of winding the weld up until it tunnels through the obstacle.
            lead = target - ee
            lead_norm = math.sqrt(lead @ lead)
            if lead_norm > MAX_TRACKING_LEAD:
                target = ee + lead * (MAX_TRACKING_LEAD / lead_norm)
            d.mocap_pos[self.mocap_id] = target
            if rotating:
                d.mocap_quat[self.mocap_id] = geometry.slerp(q0, quat, t * rot_fraction)
            if self.segment_log is not None:
                self.segment_log.append((target.copy(), d.mocap_quat[self.mocap_id].copy(), d.ctrl.copy(), chunk))
            mujoco.mj_step(m, d, nstep=chunk)
        self._contacts_valid = False

    def forward(self) -> None:
        """Recompute derived quantities (positions, contacts) after editing the state directly."""
        mujoco.mj_forward(self.model, self.data)
        self._contacts_valid = False

    def set_free_body_pose(self, joint: str, pos: np.ndarray, quat: np.ndarray) -> None:
        """Pose of a body with a free joint named ``joint``, velocities zeroed; call ``forward`` after."""
        j = self.model.joint(joint)
        qadr, vadr = self.model.jnt_qposadr[j.id], self.model.jnt_dofadr[j.id]
        self.data.qpos[qadr : qadr + 3] = pos
        self.data.qpos[qadr + 3 : qadr + 7] = np.asarray(quat) / np.linalg.norm(quat)
        self.data.qvel[vadr : vadr + 6] = 0.0

    # ----------------------------------------------------------------- snapshots
    def snapshot(self) -> dict[str, Any]:
        """Full physics state as plain numpy arrays / floats (msgpack-friendly with a numpy codec)."""
        d = self.data
        return {
            "version": SNAPSHOT_VERSION,
            "time": float(d.time),
            "qpos": d.qpos.copy(),
            "qvel": d.qvel.copy(),
            "act": d.act.copy(),
            "ctrl": d.ctrl.copy(),
            "qacc_warmstart": d.qacc_warmstart.copy(),
            "mocap_pos": d.mocap_pos.copy(),
            "mocap_quat": d.mocap_quat.copy(),
            "last_width_command": self.last_width_command,
        }

    def restore(self, snap: dict[str, Any]) -> None:
        """Inverse of ``snapshot``; shapes are checked so a snapshot of another scene is refused."""
        if snap.get("version") != SNAPSHOT_VERSION:
            raise ValueError(f"snapshot version {snap.get('version')!r} != {SNAPSHOT_VERSION}")
        d = self.data
        fields = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "mocap_pos", "mocap_quat")
        arrays = {k: np.asarray(snap[k], dtype=np.float64) for k in fields}
        for k, a in arrays.items():
            if a.shape != getattr(d, k).shape:
                raise ValueError(f"snapshot field {k!r} has shape {a.shape}, this scene needs {getattr(d, k).shape}")
        mujoco.mj_resetData(self.model, d)
        d.time = float(snap["time"])
        for k, a in arrays.items():
            getattr(d, k)[:] = a
        self.last_width_command = float(snap["last_width_command"])
        self.forward()
