"""The UAV and its dynamics, in one place: the MJCF body, its motors and the velocity controller.

DJI Matrice 300 RTK (about 6.3 kg, 81 x 67 x 43 cm): planar slide joints ``x``, ``y`` and a
yaw hinge at flight altitude, driven by force/torque motors.  :func:`velocity_controller`
runs at every physics substep and gives a first-order velocity response (0.5 s planar, 0.2 s
yaw) with the planar acceleration limited in magnitude (4 m/s^2, the same in every direction:
per-axis limits would let it accelerate 41% harder diagonally and bend straight paths).

Frames: MuJoCo is z-up and right-handed, so its yaw hinge (+z axis) turns the UAV
counter-clockwise seen from above (to the left).  The paper's positive yaw rate turns right
(clockwise), so :func:`physics_step` drives the hinge with ``-omega``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from xuav_jax._quiet import mjx, mujoco
from xuav_jax.scenes.uav import (
    MAX_ACCEL,
    MAX_YAW_ACCEL,
    TIMESTEP,
    UAV_IZZ,
    UAV_MASS,
    UAV_RGBA,
    VEL_TIME_CONSTANT,
    YAW_TIME_CONSTANT,
    actuators_xml,
    uav_body_xml,
)
from xuav_jax.sim import features


def uav_only_xml() -> str:
    """A model with the UAV alone: what MJX steps (the obstacles are static, see :mod:`xuav_jax.sim.env`)."""
    rgba = " ".join(f"{v:.4f}" for v in UAV_RGBA)
    return "\n".join(
        [
            '<mujoco model="uav">',
            f'  <option timestep="{TIMESTEP}" gravity="0 0 -9.81" integrator="Euler"/>',
            "  <asset>",
            f'    <material name="uav" rgba="{rgba}"/>',
            "  </asset>",
            "  <worldbody>",
            uav_body_xml(),
            "  </worldbody>",
            actuators_xml(),
            "</mujoco>",
        ]
    )


def physics_model():
    """The MJX model of the UAV alone and its initial data."""
    phys = mujoco.MjModel.from_xml_string(uav_only_xml())
    phys.opt.timestep = TIMESTEP
    model = mjx.put_model(phys)
    return model, mjx.make_data(model)


def velocity_controller(qvel: jax.Array, v_world: jax.Array, w_cmd_mj: jax.Array) -> jax.Array:
    """Motor forces (fx, fy, torque z) for a first-order response to the velocity command.

    ``F = m (v_cmd - v) / tau`` with ``|F| <= m * MAX_ACCEL`` (a planar magnitude limit) and
    ``T = I (w_cmd - w) / tau_yaw`` with ``|T| <= I * MAX_YAW_ACCEL``; ``w_cmd_mj`` is in
    MuJoCo's sign (counter-clockwise positive).
    """
    f = UAV_MASS * (v_world - qvel[:2]) / VEL_TIME_CONSTANT
    f_max = UAV_MASS * MAX_ACCEL
    norm = jnp.linalg.norm(f)
    f = f * jnp.minimum(1.0, f_max / jnp.maximum(norm, 1e-9))
    t_max = UAV_IZZ * MAX_YAW_ACCEL
    t = jnp.clip(UAV_IZZ * (w_cmd_mj - qvel[2]) / YAW_TIME_CONSTANT, -t_max, t_max)
    return jnp.concatenate([f, t[None]]).astype(jnp.float32)


def physics_step(model, data, action: jax.Array, substeps: int, wind: jax.Array | None = None, wind_cfg=None):
    """``substeps`` MJX steps of one control step for ``action`` in [-1, 1] (paper III-A):
    ``v_cmd = (a[0] + 1) / 2 * V_MAX`` along the current heading, ``omega_cmd = a[1] * OMEGA_MAX``
    (positive = turn right).  ``wind`` (2,) m/s: its drag (:func:`xuav_jax.sim.disturbances.drag_force`
    with ``wind_cfg``) acts on the slide joints at every substep, beside the motors."""
    from xuav_jax.sim.disturbances import drag_force

    v_cmd = (action[0] + 1.0) * 0.5 * features.V_MAX
    w_cmd = action[1] * features.OMEGA_MAX  # paper sign: positive = right

    def substep(_, d):
        yaw_now = d.qpos[2]  # the velocity command is along the current heading
        v_world = v_cmd * jnp.stack([jnp.cos(yaw_now), jnp.sin(yaw_now)])
        d = d.replace(ctrl=velocity_controller(d.qvel, v_world, -w_cmd))
        if wind is not None:
            d = d.replace(qfrc_applied=jnp.concatenate([drag_force(wind, d.qvel[:2], wind_cfg), jnp.zeros((1,), jnp.float32)]))
        return mjx.step(model, d)

    return jax.lax.fori_loop(0, substeps, substep, data)
