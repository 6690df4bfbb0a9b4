"""The sensor's side: MuJoCo's offscreen depth render of a scene from the env's camera pose.

A pinhole camera of any :class:`~xuav_jax.deploy.Intrinsics` (MJCF ``sensorsize`` and
``focal``: separate horizontal and vertical focal lengths, so 1280 x 720 at 110 x 70 deg
works) is added to the scene's world body; each frame moves it to the pose
:func:`xuav_jax.sim.depth.camera_pose` gives (``forward_offset`` ahead of the UAV, at the
flight altitude, level, along the heading).  The UAV's own geoms are hidden.  The depth buffer
(reverse Z, as ``mujoco.Renderer`` reads it) is linearised in float64 to planar depth in
metres; the background (nothing drawn: the far plane) becomes ``inf``.  ``znear`` 0.05 m,
``zfar`` 200 m: the 20 m range is resolved to well under a millimetre.  Segmentation
rendering (no lighting) is used, as ``mujoco.Renderer`` does for depth.

The OpenGL context is made explicitly (EGL by default, :func:`xuav_jax.report.video.gl_context`),
so ``MUJOCO_GL`` need not be set before mujoco is imported.
"""

from __future__ import annotations

import math

import numpy as np

from xuav_jax._quiet import mujoco
from xuav_jax.deploy import Intrinsics

ZNEAR, ZFAR = 0.05, 200.0  # metres
CAMERA = "deploy_depth"
_HIDDEN = 5  # geom group not drawn


def scene_spec(scene: str, scene_seed: int | None = None):
    """The ``mujoco.MjSpec`` of a committed scene or a generated layout (what the env loads)."""
    from xuav_jax.scenes import scene_xml
    from xuav_jax.scenes.loading import SceneError, scene_path
    from xuav_jax.scenes.layout import SCENE_KINDS

    if scene not in SCENE_KINDS:
        raise SceneError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENE_KINDS)}")
    if scene_seed is None:
        return mujoco.MjSpec.from_file(str(scene_path(scene)))
    return mujoco.MjSpec.from_string(scene_xml(scene, scene_seed))


def camera_quat(yaw: float) -> np.ndarray:
    """MuJoCo camera orientation (4,) looking along heading ``yaw``, level: the camera's -z is
    ``(cos yaw, sin yaw, 0)``, its y (image up) is world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    mat = np.array([[s, 0.0, -c], [-c, 0.0, -s], [0.0, 1.0, 0.0]])  # columns: camera x, y, z in world
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, mat.reshape(-1))
    return q


class DepthRenderer:
    """``renderer(xy, yaw) -> planar depth (height, width)`` float32 metres, ``inf`` where nothing.

    ``spec`` is the scene's ``MjSpec`` (:func:`scene_spec`), ``camera`` the env's
    :class:`~xuav_jax.sim.depth.CameraConfig` (its ``forward_offset``).
    """

    def __init__(self, spec, intrinsics: Intrinsics, camera=None, backend: str = "egl"):
        from xuav_jax.report.video import gl_context
        from xuav_jax.sim import depth

        self.camera = camera or depth.CameraConfig()
        self.intrinsics = k = intrinsics
        cam = spec.worldbody.add_camera(name=CAMERA)
        cam.resolution = [k.width, k.height]
        cam.sensor_size = [k.width, k.height]  # one length unit per pixel: focal lengths in pixels
        cam.focal_length = [k.fx, k.fy]
        # MuJoCo's principal point: the sensor centre's offset from it, in pixels (measured:
        # tests/test_deploy.py renders an off-centre camera)
        cam.principal_length = [(k.width - 1) / 2 - k.cx, (k.height - 1) / 2 - k.cy]
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, k.width)
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, k.height)
        self.model = spec.compile()
        extent = self.model.stat.extent
        self.model.vis.map.znear, self.model.vis.map.zfar = ZNEAR / extent, ZFAR / extent
        try:  # the UAV's own geoms are not obstacles (the env's camera leaves them out too)
            self.model.geom_group[self.model.geom_bodyid == self.model.body("uav").id] = _HIDDEN
        except KeyError:
            pass
        self._cam = self.model.camera(CAMERA).id
        self.data = mujoco.MjData(self.model)
        self._ctx = gl_context(backend, k.width, k.height)
        self._ctx.make_current()
        self._mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._mjr.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(self.model, maxgeom=max(1000, self.model.ngeom + 10))
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        self._option = mujoco.MjvOption()
        self._option.geomgroup[_HIDDEN] = 0
        self._vcam = mujoco.MjvCamera()
        self._vcam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._vcam.fixedcamid = self._cam
        self._pert = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, k.width, k.height)
        self._buf = np.empty((k.height, k.width), np.float32)
        zf, zn = np.float32(ZFAR), np.float32(ZNEAR)
        c = -(zf + zn) / (zf - zn)
        d = -(np.float32(2) * zf * zn) / (zf - zn)
        self._c, self._d = float(np.float32(-0.5) * c - np.float32(0.5)), float(np.float32(-0.5) * d)

    def __call__(self, xy, yaw) -> np.ndarray:
        from xuav_jax.scenes.layout import FLIGHT_ALTITUDE

        c, s, off = math.cos(float(yaw)), math.sin(float(yaw)), self.camera.forward_offset
        self.model.cam_pos[self._cam] = [float(xy[0]) + off * c, float(xy[1]) + off * s, FLIGHT_ALTITUDE]
        self.model.cam_quat[self._cam] = camera_quat(float(yaw))
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._ctx.make_current()
        mujoco.mjv_updateScene(self.model, self.data, self._option, self._pert, self._vcam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        mujoco.mjr_readPixels(None, self._buf, self._rect, self._mjr)
        depth = self._d / (self._buf.astype(np.float64) + self._c)  # undo the reverse-Z projection
        # OpenGL's rows run bottom to top; the background is at the far plane
        return np.where(depth >= 0.999 * ZFAR, np.inf, depth)[::-1].astype(np.float32)

    def close(self) -> None:
        """Free the OpenGL context (also done when the renderer is collected)."""
        if getattr(self, "_ctx", None) is not None:
            self._mjr.free()
            self._ctx.free()
            self._ctx = None
