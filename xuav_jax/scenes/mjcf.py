"""One MJCF writer for every scene kind, and the UAV body they all share.

Frames: MuJoCo is z-up and right-handed, so its yaw hinge (+z axis) turns the UAV
counter-clockwise seen from above (to the left).  The paper's positive yaw rate turns
right (clockwise), so the env drives the hinge with ``-omega``; see :mod:`xuav_jax.env`.
"""

from __future__ import annotations

import math

from xuav_jax.scenes.layout import FLIGHT_ALTITUDE, WORKSPACE_HALF, Layout

# UAV: DJI Matrice 300 RTK (about 6.3 kg, 81 x 67 x 43 cm).
UAV_MASS = 6.3  # kg
UAV_IZZ = 0.35  # kg m^2, yaw inertia
VEL_TIME_CONSTANT = 0.5  # s, first-order planar-velocity response (kv = m / tau)
YAW_TIME_CONSTANT = 0.2  # s, first-order yaw-rate response
MAX_ACCEL = 4.0  # m/s^2, actuator force limit / mass: 0 -> 8 m/s in about 2.5 s
MAX_YAW_ACCEL = math.radians(400.0)  # rad/s^2
TIMESTEP = 0.025  # s, physics step (4 substeps per 10 Hz control step)

MATERIALS = {
    "ground": (0.35, 0.45, 0.3, 1.0),
    "brick": (0.62, 0.32, 0.25, 1.0),
    "roof": (0.35, 0.18, 0.15, 1.0),
    "bark": (0.4, 0.28, 0.18, 1.0),
    "leaves": (0.2, 0.55, 0.22, 1.0),
    "wood": (0.45, 0.35, 0.25, 1.0),
    "concrete": (0.6, 0.6, 0.62, 1.0),
    "glass": (0.45, 0.6, 0.75, 1.0),
    "uav": (0.15, 0.15, 0.15, 1.0),
    "goal": (1.0, 0.2, 0.2, 0.6),
}


def _f(*values: float) -> str:
    return " ".join(f"{v:.4f}" for v in values)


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
    """Force/torque motors on the three joints; the env's velocity controller drives them.

    The controller (:func:`xuav_jax.env.velocity_controller`) is a first-order velocity
    response whose planar acceleration is limited in *magnitude* (``MAX_ACCEL``), so the UAV
    accelerates the same way in every direction (per-axis force limits would let it
    accelerate 41% harder diagonally and bend straight paths).
    """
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


def uav_only_xml() -> str:
    """A model with the UAV alone: what MJX steps (the obstacles are static, see env)."""
    return "\n".join(
        [
            '<mujoco model="uav">',
            f'  <option timestep="{TIMESTEP}" gravity="0 0 -9.81" integrator="Euler"/>',
            "  <asset>",
            f'    <material name="uav" rgba="{_f(*MATERIALS["uav"])}"/>',
            "  </asset>",
            "  <worldbody>",
            uav_body_xml(),
            "  </worldbody>",
            actuators_xml(),
            "</mujoco>",
        ]
    )


def layout_to_xml(layout: Layout, command: str = "") -> str:
    """The whole scene (ground, obstacles, UAV) as an MJCF string; deterministic."""
    counts: dict[str, int] = {}
    geoms = []
    for p in layout.primitives:
        counts[p.label] = counts.get(p.label, 0) + 1
        name = f"{p.label}_{counts[p.label]:03d}"
        size = _f(*p.size)
        geoms.append(
            f'    <geom name="{name}" type="{p.kind}" pos="{_f(*p.pos)}" size="{size}" '
            f'quat="{_f(*p.quat)}" material="{p.material}" contype="0" conaffinity="0"/>'
        )
    reach = max([abs(c) for p in layout.primitives for c in p.pos[:2]], default=0.0)
    half = max(WORKSPACE_HALF, reach) + 50.0
    lines = [
        f"<!-- xuav_jax {layout.kind} scene, seed {layout.seed}; {len(layout.primitives)} obstacle geoms. -->",
    ]
    if command:
        lines.append(f"<!-- generated by: {command} -->")
    lines += [
        f'<mujoco model="{layout.kind}_{layout.seed}">',
        f'  <option timestep="{TIMESTEP}" gravity="0 0 -9.81" integrator="Euler"/>',
        '  <visual><global offwidth="1280" offheight="720"/><map zfar="2000"/></visual>',
        '  <statistic center="0 0 20" extent="150"/>',
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.42 0.28" rgb2="0.36 0.46 0.3" width="512" height="512"/>',
    ]
    for name, rgba in MATERIALS.items():
        tex = ' texture="grid" texrepeat="60 60"' if name == "ground" else ""
        lines.append(f'    <material name="{name}" rgba="{_f(*rgba)}"{tex}/>')
    lines += [
        "  </asset>",
        "  <worldbody>",
        '    <light name="sun" directional="true" pos="0 0 300" dir="0.3 0.2 -1"/>',
        f'    <geom name="ground" type="plane" size="{half:.1f} {half:.1f} 0.1" material="ground" contype="0" conaffinity="0"/>',
        *geoms,
        uav_body_xml(),
        "  </worldbody>",
        actuators_xml(),
        "</mujoco>",
        "",
    ]
    return "\n".join(lines)
