"""Build the MuJoCo model of the soccer scene from a SceneConfig (MJCF text, then MjModel).

World frame: x from the robot's half of the field towards the goal, y to the left, z up. The
goal line is at ``x = field_length / 2``; the goal's mouth spans ``|y| < goal_width / 2``.

The robot is a planar base (slide x, slide y, hinge yaw; sturdier than wheels on a floor, see
api-notes) driven like a two-wheeled vehicle by three velocity actuators attached to a site in the
robot frame: forward speed ``v = (v_l + v_r) / 2``, yaw rate ``w = (v_r - v_l) / track`` and a
stiff zero-velocity actuator that forbids sideways slip. With a motor lag > 0 the forward and
yaw actuators have first-order filter dynamics (``act' = (ctrl - act) / tau``), which is the same
as lagging each wheel because v and w are linear in the wheel speeds.

The robot's own body is drawn in geom group 2, which the onboard camera does not render (the
camera sits on top of it); the overview camera shows everything.
"""

from __future__ import annotations

import math

from sim_render.config import SceneConfig
from sim_render.gl import mujoco
from sim_render.presets import AppearancePreset, preset
from sim_render.scene_looks import scene_parts

ROBOT_GROUP = 2  # geom group of the robot's own body, hidden from the onboard camera
CAMERA_NAME = "onboard"
OVERVIEW_CAMERA = "overview"
BALL_GEOM = "ball"
POLE_GEOMS = ("goal_pole_left", "goal_pole_right")  # left/right as seen from the field
CROSSBAR_GEOM = "goal_crossbar"
ACTUATORS = ("forward", "yaw", "lateral")


def _rgba(rgb: tuple[float, float, float]) -> str:
    return f"{rgb[0]:.4f} {rgb[1]:.4f} {rgb[2]:.4f} 1"


def scene_xml(config: SceneConfig, appearance: AppearancePreset | str | None = None) -> str:
    """Return the MJCF text of the scene described by ``config`` in the given look (studio)."""
    c = config
    parts = scene_parts(c, preset(appearance))
    wall_rgba = parts["wall_rgba"]
    gx = c.goal_line_x
    half_w = 0.5 * c.goal_width
    pr = c.goal_pole_radius
    # Poles stand just outside the mouth, on the goal line; the crossbar spans the mouth only,
    # with its top at goal_height, so each pole's top disk stays visible.
    pole_y = half_w + pr
    hl, hw, hh = 0.5 * c.robot_length, 0.5 * c.robot_width, 0.5 * c.robot_height
    clearance = 0.02
    chassis_z = clearance + hh
    cam_x = hl - c.camera_setback
    t = math.radians(c.camera_tilt_deg)
    # MuJoCo cameras look along -z with +y up: image right = robot right (-y), up tilted forward.
    xyaxes = f"0 -1 0 {math.sin(t):.6f} 0 {math.cos(t):.6f}"
    kv_forward = (
        c.robot_mass * 300.0
    )  # servo time constant 1/300 s: motor_lag alone shapes the response
    inertia_z = c.robot_mass * (c.robot_length**2 + c.robot_width**2) / 12.0
    kv_yaw = inertia_z * 300.0
    kv_lateral = c.robot_mass * 600.0
    if c.motor_lag > 0:
        dyn = f'dyntype="filter" dynprm="{c.motor_lag:.6f}"'
    else:
        dyn = 'dyntype="none"'
    v_max = c.wheel_speed
    w_max = c.max_yaw_rate
    line = 0.02
    fl, fw = 0.5 * c.field_length, 0.5 * c.field_width
    lines = [
        ("line_side_left", 0.0, fw, fl, line),
        ("line_side_right", 0.0, -fw, fl, line),
        ("line_end_goal", fl, 0.0, line, fw),
        ("line_end_back", -fl, 0.0, line, fw),
        ("line_half", 0.0, 0.0, line, fw),
    ]
    line_xml = "\n".join(
        f'    <geom name="{n}" type="box" pos="{x:.4f} {y:.4f} 0.0005" size="{sx:.4f} {sy:.4f} 0.0005" '
        f'rgba="{_rgba(c.line_rgb)}" contype="0" conaffinity="0"/>'
        for n, x, y, sx, sy in lines
    )
    # Grey walls around the floor stand in for a sky (a skybox costs ~1.6 ms a frame in Mesa).
    wx, wy, wh = fl + 4.0, fw + 4.0, 2.5
    walls = [(wx, 0.0, 0.05, wy), (-wx, 0.0, 0.05, wy), (0.0, wy, wx, 0.05), (0.0, -wy, wx, 0.05)]
    extent = 20.0  # set explicitly: znear and zfar below are fractions of it
    wall_xml = "\n".join(
        f'    <geom name="wall_{i}" type="box" pos="{x:.3f} {y:.3f} {wh:.3f}" size="{sx:.3f} {sy:.3f} {wh:.3f}" '
        f'rgba="{wall_rgba}" contype="0" conaffinity="0"/>'
        for i, (x, y, sx, sy) in enumerate(walls)
    )
    return f"""<mujoco model="lfe_soccer">
  <compiler angle="radian" autolimits="true"/>
  <statistic extent="{extent:.1f}" center="0 0 0.5"/>
  <option timestep="{c.timestep:.8f}" integrator="implicitfast" gravity="0 0 -9.81">
    <!-- No solver warm start: the physics state alone determines the next step, so batched
         rollouts in any chunking equal a plain mj_step loop bit for bit. -->
    <flag warmstart="disable"/>
  </option>
  <visual>
    <global offwidth="{max(640, c.image_width)}" offheight="{max(480, c.image_height)}"/>
    <quality shadowsize="{parts["shadowsize"]}" offsamples="0" numquads="1"/>
    <headlight ambient="{parts["ambient"]} {parts["ambient"]} {parts["ambient"]}" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <!-- znear and zfar are fractions of the model extent: a near plane at 1 cm keeps a ball
         touching the robot and a crossbar just ahead in view (the default, 1 % of the extent,
         clipped everything closer than 24 cm). -->
    <map znear="{0.01 / extent:.6f}" zfar="{60.0 / extent:.6f}"/>
  </visual>
  <asset>
    {parts["floor_material"]}
    <material name="ball" rgba="{_rgba(c.ball_rgb)}" specular="{parts["specular"]}" shininess="0.2"/>
    <material name="goal" rgba="{_rgba(c.goal_rgb)}" specular="{parts["specular"]}" shininess="0.2"/>
    <material name="robot" rgba="0.35 0.35 0.38 1" specular="0.2"/>{parts["extra_assets"]}
  </asset>
  <default>
    <geom solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </default>
  <worldbody>
    {parts["lights"]}
    <geom name="floor" type="plane" size="{fl + 4:.3f} {fw + 4:.3f} 2.0" material="floor"
          contype="1" conaffinity="1" friction="1 0.005 0.0001"/>
{line_xml}
{wall_xml}{parts["extra_geoms"]}
    <geom name="{POLE_GEOMS[0]}" type="cylinder" pos="{gx:.4f} {pole_y:.4f} {0.5 * c.goal_height:.4f}"
          size="{pr:.4f} {0.5 * c.goal_height:.4f}" material="goal" contype="1" conaffinity="1"/>
    <geom name="{POLE_GEOMS[1]}" type="cylinder" pos="{gx:.4f} {-pole_y:.4f} {0.5 * c.goal_height:.4f}"
          size="{pr:.4f} {0.5 * c.goal_height:.4f}" material="goal" contype="1" conaffinity="1"/>
    <geom name="{CROSSBAR_GEOM}" type="box" pos="{gx:.4f} 0 {c.goal_height - pr:.4f}"
          size="{pr:.4f} {half_w:.4f} {pr:.4f}" material="goal" contype="1" conaffinity="1"/>
    <camera name="{OVERVIEW_CAMERA}" pos="{-fl - 1.0:.3f} 0 3.2" xyaxes="0 -1 0 0.8 0 0.6" fovy="60"/>
    <body name="ball" pos="0 0 {c.ball_radius:.4f}">
      <freejoint name="ball"/>
      <geom name="{BALL_GEOM}" type="sphere" size="{c.ball_radius:.4f}" mass="{c.ball_mass:.4f}"
            material="ball" condim="6" contype="3" conaffinity="3"
            friction="{c.ball_friction:.4f} {c.ball_rolling_friction:.5f} {c.ball_rolling_friction:.5f}"/>
    </body>
    <body name="robot" pos="0 0 0">
      <joint name="robot_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="robot_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="robot_yaw" type="hinge" axis="0 0 1" damping="0"/>
      <inertial pos="0 0 {chassis_z:.4f}" mass="{c.robot_mass:.4f}"
                diaginertia="{inertia_z:.6f} {inertia_z:.6f} {inertia_z:.6f}"/>
      <site name="drive" pos="0 0 0"/>
      <geom name="chassis" type="box" pos="0 0 {chassis_z:.4f}" size="{hl:.4f} {hw:.4f} {hh:.4f}"
            material="robot" group="{ROBOT_GROUP}" contype="2" conaffinity="2" friction="0.4 0.005 0.0001" mass="0"/>
      <geom name="wheel_left" type="cylinder" pos="0 {0.5 * c.wheel_track:.4f} 0.05" zaxis="0 1 0"
            size="0.05 0.015" rgba="0.1 0.1 0.1 1" group="{ROBOT_GROUP}" contype="0" conaffinity="0" mass="0"/>
      <geom name="wheel_right" type="cylinder" pos="0 {-0.5 * c.wheel_track:.4f} 0.05" zaxis="0 1 0"
            size="0.05 0.015" rgba="0.1 0.1 0.1 1" group="{ROBOT_GROUP}" contype="0" conaffinity="0" mass="0"/>
      <geom name="mast" type="cylinder" pos="{cam_x:.4f} 0 {0.5 * (c.robot_height + clearance + c.camera_height):.4f}"
            size="0.01 {max(0.005, 0.5 * (c.camera_height - c.robot_height - clearance)):.4f}"
            rgba="0.2 0.2 0.2 1" group="{ROBOT_GROUP}" contype="0" conaffinity="0" mass="0"/>
      <camera name="{CAMERA_NAME}" pos="{cam_x:.4f} 0 {c.camera_height:.4f}" xyaxes="{xyaxes}"
              fovy="{c.camera_fovy_deg:.4f}"/>
    </body>
  </worldbody>
  <actuator>
    <general name="forward" site="drive" gear="1 0 0 0 0 0" {dyn} gaintype="fixed" gainprm="{kv_forward:.4f}"
             biastype="affine" biasprm="0 0 {-kv_forward:.4f}" ctrlrange="{-v_max:.5f} {v_max:.5f}"/>
    <general name="yaw" site="drive" gear="0 0 0 0 0 1" {dyn} gaintype="fixed" gainprm="{kv_yaw:.6f}"
             biastype="affine" biasprm="0 0 {-kv_yaw:.6f}" ctrlrange="{-w_max:.5f} {w_max:.5f}"/>
    <general name="lateral" site="drive" gear="0 1 0 0 0 0" gaintype="fixed" gainprm="0"
             biastype="affine" biasprm="0 0 {-kv_lateral:.4f}"/>
  </actuator>
</mujoco>
"""


def load_scene(
    config: SceneConfig | None = None, appearance: AppearancePreset | str | None = None
) -> mujoco.MjModel:
    """Compile the scene for ``config`` (default scene when None) in a look (studio when None)."""
    return mujoco.MjModel.from_xml_string(scene_xml(config or SceneConfig(), appearance))
