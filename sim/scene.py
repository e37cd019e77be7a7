"""MJCF for the shared scene: table, lights, cameras and the floating parallel-jaw gripper.

A task contributes its objects as an MJCF fragment; ``build_scene_xml`` wraps them in the common scene.

Gripper model: a free-floating body welded (soft equality constraint) to a mocap body that the
controller moves, so the gripper follows pose targets but still yields to contact. Two fingers on
prismatic joints are driven by force-limited position actuators: a grasp holds by friction at a
bounded squeeze force and can slip. The gripper frame's origin is the tool centre point (TCP) between
the finger pads; its identity orientation points the fingers down (-z) with the jaws closing along x.
"""

from __future__ import annotations

import numpy as np

from sim.geometry import look_at_xyaxes
from sim.spec import MAX_WIDTH, PHYSICS_TIMESTEP

TABLE_HALF = 0.4  # table top is 0.8 x 0.8 m, its surface at z = 0
FINGER_TRAVEL = MAX_WIDTH / 2  # each finger's slide range, metres
PAD_HALF = (0.006, 0.011, 0.02)  # finger pad half-sizes: thickness (x), depth (y), height (z)
GRIP_FORCE = 12.0  # N, squeeze force limit of each finger: a heavy or off-centre load can slip
FINGER_KP = 600.0  # N/m, position gain of the finger actuators
FINGER_DAMPING = 60.0  # Ns/m: fingers close at ~0.2 m/s, like a real parallel gripper
PAD_FRICTION = "1.0 0.02 0.0005"  # sliding, torsional, rolling
# Pads are stiffer than the weld that drives the gripper, so pushing on a blocked object cannot
# squeeze a pad through it (the pads' priority makes these the contact's parameters).
PAD_SOLREF = "0.004 1"
PAD_SOLIMP = "0.95 0.99 0.001"
# The table is as stiff as the pads, and its solmix makes its solref / solimp (not the object's soft
# defaults) those of every table contact: a pad pressing an object down squeezed a 50 g tape roll 2 cm
# into the table, and the wedged roll then shot out at ~3 m/s, off the table. Friction still mixes by max.
# The cost: a pad landing on a light object's rim at full speed can flip it up (the weld has no force limit).
TABLE_SOLMIX = 1000.0
FRONT_CAMERA_POS = np.array([0.72, 0.0, 0.7])
FRONT_CAMERA_TARGET = np.array([0.0, 0.0, 0.06])
FRONT_CAMERA_FOVY = 42.0
WRIST_CAMERA_FOVY = 75.0
GRIPPER_HOME = (0.0, 0.0, 0.25)
# Software (llvmpipe/EGL) rendering cost is dominated by the shadow map: 512 keeps ~150 frames/s per
# 96 x 96 camera on 2 cores (2048 gives ~40) and still casts the contact shadows that show heights.
SHADOW_MAP_SIZE = 512


def free_box_xml(name: str, half: float | tuple[float, float, float], mass: float, attrs: str,
                 pos: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str:
    """A free-floating box body whose one geom shares its name (cubes, blocks, ice, the stirring stick).

    ``half``: one half-size for a cube or three; ``attrs``: the geom's other attributes (material or rgba,
    friction, condim, collision bits). Tasks place the body on reset, so ``pos`` only seeds the model.
    """
    hx, hy, hz = (half, half, half) if isinstance(half, int | float) else half
    return f"""
    <body name="{name}" pos="{pos[0]} {pos[1]} {pos[2]}">
      <freejoint name="{name}"/>
      <geom name="{name}" type="box" size="{hx} {hy} {hz}" mass="{mass}" {attrs}/>
    </body>"""


def _finger_xml(side: str, sign: int) -> str:
    """One finger: a slide joint opening along ``sign`` * x, a link and a high-friction pad."""
    px, py, pz = PAD_HALF
    return f"""
      <body name="{side}_finger" gravcomp="1">
        <joint name="{side}_finger" type="slide" axis="{sign} 0 0" range="0 {FINGER_TRAVEL}" damping="{FINGER_DAMPING}"
               armature="0.01"/>
        <inertial pos="{sign * 0.01} 0 0.03" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="{side}_link" type="box" pos="{sign * (px + 0.002)} 0 0.045" size="0.004 0.009 0.025"
              material="gripper_light"/>
        <geom name="{side}_pad" type="box" pos="{sign * px} 0 0" size="{px} {py} {pz}"
              material="pad" friction="{PAD_FRICTION}" condim="4" priority="1"
              solref="{PAD_SOLREF}" solimp="{PAD_SOLIMP}"/>
      </body>"""


_GRIPPER_XML = f"""
    <body name="ee_target" mocap="true" pos="{GRIPPER_HOME[0]} {GRIPPER_HOME[1]} {GRIPPER_HOME[2]}">
      <site name="ee_target" size="0.006" rgba="1 0.5 0 0" group="5"/>
    </body>
    <body name="gripper" pos="{GRIPPER_HOME[0]} {GRIPPER_HOME[1]} {GRIPPER_HOME[2]}" gravcomp="1">
      <freejoint name="gripper"/>
      <inertial pos="0 0 0.08" mass="0.6" diaginertia="0.002 0.002 0.002"/>
      <site name="tcp" size="0.004" rgba="1 1 0 0" group="5"/>
      <geom name="palm" type="box" pos="0 0 0.075" size="0.058 0.022 0.012" material="gripper_dark"/>
      <geom name="wrist_link" type="cylinder" pos="0 0 0.115" size="0.022 0.03" material="gripper_light"/>
      <camera name="wrist" pos="0 0.045 0.058" xyaxes="1 0 0 0 0.94 -0.342" fovy="{WRIST_CAMERA_FOVY}"/>
{_finger_xml("left", 1)}
{_finger_xml("right", -1)}
    </body>
"""

_ACTUATOR_XML = f"""
  <contact>
    <!-- closed on nothing, the joint limits stop the fingers; pad-on-pad contact only adds chatter -->
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>
  <equality>
    <weld name="ee_weld" body1="ee_target" body2="gripper" solref="0.02 1" solimp="0.9 0.95 0.001"/>
  </equality>
  <actuator>
    <position name="left_finger" joint="left_finger" kp="{FINGER_KP}" ctrlrange="0 {FINGER_TRAVEL}"
              forcerange="{-GRIP_FORCE} {GRIP_FORCE}"/>
    <position name="right_finger" joint="right_finger" kp="{FINGER_KP}" ctrlrange="0 {FINGER_TRAVEL}"
              forcerange="{-GRIP_FORCE} {GRIP_FORCE}"/>
  </actuator>
"""


def build_scene_xml(
    task_name: str, objects_xml: str, assets_xml: str = "", extra_xml: str = "", offscreen: tuple[int, int] = (640, 480),
    shadow_size: int = SHADOW_MAP_SIZE,
) -> str:
    """Complete MJCF for one task: the common scene plus the task's objects (children of worldbody)
    and any extra top-level sections."""
    front_xyaxes = look_at_xyaxes(FRONT_CAMERA_POS, FRONT_CAMERA_TARGET)
    cam = " ".join(f"{v:.4f}" for v in FRONT_CAMERA_POS)
    return f"""
<mujoco model="skillshot_{task_name}">
  <compiler angle="radian" autolimits="true"/>
  <statistic center="0 0 0.1" extent="0.8"/>
  <option timestep="{PHYSICS_TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="{offscreen[0]}" offheight="{offscreen[1]}"/>
    <quality shadowsize="{shadow_size}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.34 0.38" rgb2="0.26 0.28 0.31" width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <texture name="table" type="2d" builtin="flat" rgb1="0.72 0.62 0.5" width="16" height="16"/>
    <material name="table" texture="table" rgba="0.75 0.65 0.52 1"/>
    <material name="gripper_dark" rgba="0.18 0.18 0.2 1"/>
    <material name="gripper_light" rgba="0.7 0.7 0.74 1"/>
    <material name="pad" rgba="0.1 0.1 0.1 1"/>
    {assets_xml}
  </asset>
  <worldbody>
    <light name="key" pos="0.1 -0.1 1.5" dir="-0.05 0.05 -1" diffuse="0.6 0.6 0.6" directional="true" castshadow="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 0.1" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="{TABLE_HALF} {TABLE_HALF} 0.02" material="table"
          solref="{PAD_SOLREF}" solimp="{PAD_SOLIMP}" solmix="{TABLE_SOLMIX}"/>
    <geom name="table_leg" type="box" pos="0 0 -0.4" size="0.05 0.05 0.36" material="gripper_dark" contype="0" conaffinity="0"/>
    <camera name="front" pos="{cam}" xyaxes="{front_xyaxes}" fovy="{FRONT_CAMERA_FOVY}"/>
    {_GRIPPER_XML}
    {objects_xml}
  </worldbody>
  {_ACTUATOR_XML}
  {extra_xml}
</mujoco>
"""
