"""The UAV's model: mass, inertia, actuator limits and its MJCF body (what every scene adds).

:mod:`xuav_jax.sim.dynamics` drives these actuators; :mod:`xuav_jax.scenes.mjcf` writes them into
each scene.
"""

import math

from xuav_jax.scenes.layout import FLIGHT_ALTITUDE

UAV_MASS = 6.3  # kg
UAV_IZZ = 0.35  # kg m^2, yaw inertia
VEL_TIME_CONSTANT = 0.5  # s, first-order planar-velocity response (kv = m / tau)
YAW_TIME_CONSTANT = 0.2  # s, first-order yaw-rate response
MAX_ACCEL = 4.0  # m/s^2, actuator force limit / mass: 0 -> 8 m/s in about 2.5 s
MAX_YAW_ACCEL = math.radians(400.0)  # rad/s^2
TIMESTEP = 0.025  # s, physics step (4 substeps per 10 Hz control step)
UAV_RGBA = (0.15, 0.15, 0.15, 1.0)


def uav_body_xml(indent: str = "    ") -> str:
    """The UAV body: planar slide joints x, y and a yaw hinge at ``FLIGHT_ALTITUDE``."""
    i = indent
    return "\n".join(
        [
            f'{i}<body name="uav" pos="0 0 {FLIGHT_ALTITUDE:.1f}">',
            f'{i}  <joint name="x" type="slide" axis="1 0 0"/>',
            f'{i}  <joint name="y" type="slide" axis="0 1 0"/>',
            f'{i}  <joint name="yaw" type="hinge" axis="0 0 1"/>',
            f'{i}  <inertial pos="0 0 0" mass="{UAV_MASS}" diaginertia="0.3 0.3 {UAV_IZZ}"/>',
            f'{i}  <geom name="uav_arm1" type="box" size="0.405 0.04 0.04" euler="0 0 45" material="uav" contype="0" conaffinity="0"/>',
            f'{i}  <geom name="uav_arm2" type="box" size="0.405 0.04 0.04" euler="0 0 -45" material="uav" contype="0" conaffinity="0"/>',
            f'{i}  <geom name="uav_core" type="box" size="0.15 0.12 0.1" material="uav" contype="0" conaffinity="0"/>',
            # Camera looks along the body +x axis (MuJoCo cameras look along their -z).
            f'{i}  <camera name="depth" pos="0.2 0 0" xyaxes="0 -1 0 0 0 1" fovy="70"/>',
            f"{i}</body>",
        ]
    )


def actuators_xml(indent: str = "  ") -> str:
    """Force/torque motors on the three joints; :func:`velocity_controller` drives them."""
    f_max = UAV_MASS * MAX_ACCEL
    t_max = UAV_IZZ * MAX_YAW_ACCEL
    i = indent
    return "\n".join(
        [
            f"{i}<actuator>",
            f'{i}  <motor name="fx" joint="x" gear="1" ctrllimited="true" ctrlrange="{-f_max:.4f} {f_max:.4f}"/>',
            f'{i}  <motor name="fy" joint="y" gear="1" ctrllimited="true" ctrlrange="{-f_max:.4f} {f_max:.4f}"/>',
            f'{i}  <motor name="tz" joint="yaw" gear="1" ctrllimited="true" ctrlrange="{-t_max:.4f} {t_max:.4f}"/>',
            f"{i}</actuator>",
        ]
    )
