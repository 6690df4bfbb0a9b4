"""A metric depth image plus goal and odometry -> the features, as the env computes them.

The env's camera (:mod:`xuav_jax.sim.depth`) gives each cell of its depth grid (``grid_rows x
grid_cols``, 5 x 5 by default) the closest *planar* depth (metres along the optical axis) of
anything in the cell's view volume: columns are equiangular in azimuth (five 22 deg bands of the
110 deg for 5 x 5), rows uniform in ``z / x`` over
``+-tan(35 deg)`` (pinhole rows), the cell the cone ``u[j+1] <= y/x <= u[j], w[i+1] <= z/x <=
w[i]`` (:func:`xuav_jax.sim.depth.image_edges`).  A real depth camera (ZED 2, MuJoCo's
offscreen depth render) is a pinhole camera: pixel ``(r, c)`` looks along ``y / x = -(c - cx)
/ fx``, ``z / x = -(r - cy) / fy``.  :class:`DepthGrid` gives each cell the pixels whose
footprint (centre +- half a pixel) meets the cell's cone, so the one pixel straddling a cell
edge counts on both sides, as the exact camera counts a point on an edge plane (the five
column bands of 5 x 5 are of unequal pixel widths: 349, 205, 176, 205, 349 at 1280 px), takes each cell's
minimum and encodes it as the env does: ``(20 - d) / 20`` for ``d <= 20`` m, 0 (vacant)
beyond (:mod:`xuav_jax.sim.features`).  A pixel reports the depth at its centre ray, so what
lies wholly between pixel centres (a sliver of a pole's edge in a cell) is missed: the check
(:mod:`~xuav_jax.deploy.check`) measures how often.  Pixels outside the
env's field of view are ignored; an image that does not cover it is refused.

Planar or ray depth: the ZED SDK's ``DEPTH`` measure and MuJoCo's depth buffer are planar
(z-buffer) depth, the default; a ray-distance image (``kind="ray"``, e.g. a lidar-style
range image on the same pinhole grid) is converted per pixel by ``x = r / sqrt(1 + u^2 + w^2)``.

Depth images come as cameras save them (:func:`read_depth_image`, and :class:`DepthGrid` takes
either array):

* 16-bit (``uint16``; a 16-bit grayscale PNG or a ``.npy``): millimetres, as the ZED and
  RealSense tools save depth, with 0 = no data, read as nothing within range (:data:`NO_DATA_MM`);
* float (``float32``/``float64``; a ``.npy``): metres (``units="mm"``: millimetres); ``+inf``
  reads as nothing within range (ZED's "too far").

What a float image's zeros and units mean is decided on the image as a whole, never per cell:

* zeros: a float image with a pixel at exactly 0 is refused unless ``zeros`` says what 0 is:
  ``"no-data"`` (read as nothing within range, as a 16-bit image's; a millimetre image divided by
  1000 keeps its no-data zeros) or ``"obstacle"`` (something at the camera).  No depth camera
  measures 0 m, so a zero is either of the two, and reading the wrong one flies the wrong command.
* units: a float image taken for metres (``units=None``) whose farthest finite pixel is beyond
  :data:`MAX_FINITE_DEPTH`, or whose nearest nonzero pixel is beyond :data:`MIN_NEAREST_DEPTH`,
  looks like millimetres and is refused (``units="mm"`` reads it, ``units="m"`` insists on metres
  and skips this check).  A millimetre image whose every return lies within 1 m and one within
  0.1 m would pass for metres: no rule on the image tells the two apart there.

NaN (ZED's "unknown"), negative values (ZED's ``-inf``, "too close"), an all-zero frame, other
integer types and 8-bit PNGs are refused with one line (:class:`DepthImageError`): which value
an unknown pixel should take is the flight computer's decision, not ours.

A camera whose image does not cover the env camera's field of view (``env.camera.fov_h_deg x
fov_v_deg``, 110 x 70 deg by default) is refused by :class:`DepthGrid` in degrees, with the
``python -m xuav_jax.train`` flags of a policy for that camera.

State features (:func:`state_features`) take the odometry in the env's frame: world ``x, y``
(metres, ENU), heading ``yaw`` (radians, counter-clockwise from +x), planar speed (m/s) and
yaw rate (rad/s, counter-clockwise positive, as MuJoCo's ``qvel[2]`` and ROS's REP 103); the
feature's sign is the paper's (positive = turning right).

The rest of the room: :mod:`~xuav_jax.deploy.render` (MuJoCo's offscreen depth camera at the
env's camera pose), :mod:`~xuav_jax.deploy.pilot` (frame -> command -> explanation, the card
check), :mod:`~xuav_jax.deploy.check` (the measurement against the env's exact camera) and
the command (``python -m xuav_jax.deploy``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from xuav_jax.errors import UserError
from xuav_jax.sim import features

KINDS = ("planar", "ray")
NO_DATA_MM = 0
"""the no-data value of a 16-bit millimetre depth image (ZED, RealSense): nothing within range"""
IMAGE_SUFFIXES = (".png", ".npy")
MAX_IMAGE_SIDE = 16384
"""pixels: the widest and tallest depth image read (``deploy --resolution``'s bound; a ZED 2's is
2208 x 1242); a file's header is checked against it before a pixel is decoded"""
MAX_IMAGE_PIXELS = 2**26
"""pixels: the most a depth image read holds (8192 x 8192: 128 MiB of 16-bit pixels, 512 MiB as
float64 metres), below Pillow's own bomb bound, so a PNG "bomb" of a few hundred kB is refused
from its header"""
MAX_FINITE_DEPTH = 1000.0
"""metres: a float image with a finite pixel beyond this is taken for millimetres (a ZED 2 reports
at most 40 m, and ``inf`` beyond)"""
MIN_NEAREST_DEPTH = 100.0
"""metres: a float image whose nearest nonzero pixel is beyond this is taken for millimetres (a
depth camera in millimetres reports at least its minimum range, some 100-300 mm; one in metres
that sees anything sees the ground or an obstacle well within 100 m)"""
UNITS = ("m", "mm")
"""a float image's units (``DepthGrid(units=)``, ``deploy --units``); 16-bit images are millimetres"""
ZEROS = ("no-data", "obstacle")
"""what a float image's zeros mean (``DepthGrid(zeros=)``, ``deploy --zeros``); a 16-bit image's are no data"""


class DepthImageError(UserError):
    """A depth image that is not float metres or 16-bit millimetres of the camera's shape (one line)."""


def millimetres_to_metres(image: np.ndarray) -> np.ndarray:
    """A ``uint16`` image of millimetres -> float32 metres, :data:`NO_DATA_MM` pixels ``inf`` (nothing within range)."""
    image = np.asarray(image)
    return np.where(image == NO_DATA_MM, np.float32(np.inf), image.astype(np.float32) / np.float32(1000.0))


def read_depth_image(path) -> np.ndarray:
    """The depth image in file ``path``: a 16-bit grayscale PNG (millimetres, 0 = no data) as
    ``uint16``, or a ``.npy`` array (float metres, or ``uint16`` millimetres) as stored;
    :class:`DepthImageError` (one line) for a missing file or another format."""
    from pathlib import Path

    path = Path(path)
    try:
        exists = path.is_file()
    except OSError as e:  # a path no file system takes (longer than PATH_MAX)
        raise DepthImageError(f"depth image {str(path)[:60]}... cannot be read: {e.strerror}") from None
    if not exists:
        raise DepthImageError(f"depth image {path} does not exist")
    suffix = path.suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise DepthImageError(f"depth image {path}: pass a .png (16-bit millimetres, 0 = no data) or a .npy "
                              "(float metres or uint16 millimetres)")
    if suffix == ".png":
        from PIL import Image, UnidentifiedImageError

        try:
            _check_sides(path, _png_size(path))  # before Pillow reads it: its own bomb check raises, or warns
            with Image.open(path) as im:
                mode, image = im.mode, np.asarray(im)
        except (OSError, UnidentifiedImageError, ValueError) as e:
            raise DepthImageError(f"depth image {path} is not a readable PNG ({type(e).__name__})") from None
        if not mode.startswith("I"):
            raise DepthImageError(f"depth image {path} is a {mode} PNG, not 16-bit grayscale: save depth as 16-bit "
                                  "millimetres (0 = no data)")
        if image.dtype != np.uint16:  # Pillow's 32-bit 'I' mode for a 16-bit file
            if image.min() < 0 or image.max() > 65535:
                raise DepthImageError(f"depth image {path} holds values outside 16 bits: save depth as 16-bit millimetres")
            image = image.astype(np.uint16)
        return image
    try:
        image = np.load(path, mmap_mode="r", allow_pickle=False)  # the header, mapped: no pixel read yet
        if isinstance(image, np.ndarray):
            if image.ndim == 2:
                _check_sides(path, image.shape[::-1])
            elif image.size > MAX_IMAGE_PIXELS:  # not an image: its shape's refusal comes later, not its bytes
                raise DepthImageError(f"depth image {path} holds {image.size} values in shape {image.shape}, more than "
                                      f"the {MAX_IMAGE_PIXELS} pixels of the largest depth image read")
            image = np.array(image)
    except (OSError, ValueError, EOFError) as e:
        raise DepthImageError(f"depth image {path} is not a .npy array ({type(e).__name__})") from None
    if not isinstance(image, np.ndarray):  # an .npz archive
        image.close()
        raise DepthImageError(f"depth image {path} is not a .npy array (an .npz archive: save one array with np.save)")
    return image


def _png_size(path) -> tuple[int, int]:
    """(width, height) from a PNG's header (its IHDR chunk); (0, 0) for a file that is not a PNG,
    which Pillow then refuses."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return 0, 0
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _check_sides(path, size: tuple) -> None:
    """``DepthImageError`` unless ``size`` (width, height) is at most :data:`MAX_IMAGE_SIDE` each way
    and :data:`MAX_IMAGE_PIXELS` in all."""
    if max(size) > MAX_IMAGE_SIDE or size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise DepthImageError(f"depth image {path} is {size[0]}x{size[1]} pixels; a depth image read is at most "
                              f"{MAX_IMAGE_SIDE} a side and {MAX_IMAGE_PIXELS} pixels (a ZED 2's is 2208x1242)")


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """A pinhole depth camera: image size and focal lengths / principal point in pixels.

    Pixel centres lie at integer coordinates (OpenCV's and the ZED SDK's convention): pixel
    ``(r, c)`` looks along ``(1, -(c - cx) / fx, -(r - cy) / fy)`` in the camera frame
    (x forward, y left, z up)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, fov_h_deg: float = 110.0, fov_v_deg: float = 70.0) -> "Intrinsics":
        """A centred camera whose image spans ``fov_h_deg x fov_v_deg`` exactly (edge to edge).

        ZED 2-like 720p: ``Intrinsics.from_fov(1280, 720)`` (non-square pixels: fx 448.1,
        fy 514.1; the ZED's own calibration gives the real ones)."""
        return cls(int(width), int(height), width / 2 / math.tan(math.radians(fov_h_deg) / 2),
                   height / 2 / math.tan(math.radians(fov_v_deg) / 2), (width - 1) / 2, (height - 1) / 2)

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """``y / x`` of each column's centre ray (width,) and ``z / x`` of each row's (height,), float64."""
        return (self.cx - np.arange(self.width)) / self.fx, (self.cy - np.arange(self.height)) / self.fy

    def fov_deg(self) -> tuple[float, float]:
        """The field of view the image spans edge to edge, if centred (degrees)."""
        return (math.degrees(2 * math.atan(self.width / 2 / self.fx)), math.degrees(2 * math.atan(self.height / 2 / self.fy)))

    def edge_slopes(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """How far the image reaches from the optical axis, as slopes of its outer pixel edges:
        ``(left, right)`` in ``|y / x|`` and ``(top, bottom)`` in ``|z / x|``."""
        return (((self.cx + 0.5) / self.fx, (self.width - 0.5 - self.cx) / self.fx),
                ((self.cy + 0.5) / self.fy, (self.height - 0.5 - self.cy) / self.fy))

    def centred_fov_deg(self) -> tuple[float, float]:
        """The field of view (horizontal, vertical) degrees the image covers about its optical axis:
        twice the smaller half-angle each way (an off-centre principal point covers less on one side)."""
        (left, right), (top, bottom) = self.edge_slopes()
        return math.degrees(2 * math.atan(min(left, right))), math.degrees(2 * math.atan(min(top, bottom)))


def _bands(centres: np.ndarray, edges: np.ndarray, what: str, pixel: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel ranges of the bands between ``edges`` (n + 1,), as ``(first, end)`` (n,) each.

    ``centres`` (pixels,) and ``edges`` are slopes, decreasing; a pixel's footprint is its
    centre +- half a ``pixel``.  A band holds every pixel whose footprint meets it: the pixel
    whose footprint holds an edge belongs to both bands, as the exact camera gives a point on a
    cell's edge plane to both cells.  ``DepthImageError`` if the image does not reach the outer
    edges (:class:`DepthGrid` says so in degrees first) or a band holds no pixel centre."""
    half = 0.5 * pixel
    if centres[0] + half < edges[0] - _SLACK or centres[-1] - half > edges[-1] + _SLACK:
        raise DepthImageError(f"the image does not cover the camera's {what} field of view "
                              f"(slopes {centres[0] + half:+.4f}..{centres[-1] - half:+.4f}, the cells need "
                              f"{edges[0]:+.4f}..{edges[-1]:+.4f})")
    v, e = -centres, -np.asarray(edges, np.float64)  # increasing
    inner = np.searchsorted(v, e, side="left")  # first pixel centre at or past each edge
    if np.any(np.diff(inner) < 1):
        raise DepthImageError(f"the image is too coarse: some {what} band of the depth grid holds no pixel centre "
                              f"({np.diff(inner).tolist()} pixels per band)")
    first = np.searchsorted(v + half, e[:-1], side="right")  # first footprint reaching past the band's start
    end = np.searchsorted(v - half, e[1:], side="left")  # one past the last footprint starting before its end
    return first, end


_SLACK = 1e-9
"""slope by which an image edge may fall short of a cell edge (float rounding of ``from_fov``)"""


def check_field_of_view(intrinsics: Intrinsics, camera) -> None:
    """``DepthImageError`` (one line) unless the image covers ``camera``'s field of view
    (``fov_h_deg x fov_v_deg`` about the optical axis): it names what the policy's camera needs,
    what this one covers and the ``python -m xuav_jax.train`` flags of a policy for it."""
    (left, right), (top, bottom) = intrinsics.edge_slopes()
    need_h, need_v = math.tan(math.radians(camera.fov_h_deg) / 2), math.tan(math.radians(camera.fov_v_deg) / 2)
    if min(left, right) >= need_h - _SLACK and min(top, bottom) >= need_v - _SLACK:
        return
    have_h, have_v = intrinsics.centred_fov_deg()
    fits = {"fov_h_deg": (camera.fov_h_deg, have_h), "fov_v_deg": (camera.fov_v_deg, have_v)}
    flags = " ".join(f"--env.camera.{name} {max(math.floor(have * 10 + 1e-6) / 10, 0.1):g}"
                     for name, (need, have) in fits.items() if have < need - 1e-9)
    raise DepthImageError(f"this depth camera covers {have_h:.1f} x {have_v:.1f} deg (horizontal x vertical, about its "
                          f"optical axis) but the policy's camera needs {camera.fov_h_deg:g} x {camera.fov_v_deg:g} deg "
                          f"(env.camera.fov_h_deg x fov_v_deg): train a policy for this camera with python -m xuav_jax.train "
                          f"{flags}, then fly it with the same flags and --checkpoint runs/<name>/policy.msgpack")


class DepthGrid:
    """Depth image (height, width) -> the depth features (grid_rows * grid_cols,), as the env's camera.

    ``intrinsics`` is the image's camera, ``camera`` the env's (:class:`xuav_jax.sim.depth.CameraConfig`:
    its field of view and range), ``kind`` ``planar`` (z-buffer depth, the default) or ``ray``;
    ``units`` and ``zeros`` what a float image's values and zeros mean (:data:`UNITS`,
    :data:`ZEROS`; ``None``: metres, and zeros refused; the module docstring).
    The pixel bands are computed once here; a call is ten block minima.
    """

    def __init__(self, intrinsics: Intrinsics, camera=None, kind: str = "planar", units: str | None = None,
                 zeros: str | None = None):
        from xuav_jax.sim import depth

        camera = camera or depth.CameraConfig()
        if kind not in KINDS:
            raise DepthImageError(f"depth kind must be one of {', '.join(KINDS)}, got {kind!r}")
        if units not in (None, *UNITS):
            raise DepthImageError(f"depth units must be one of {', '.join(UNITS)}, got {units!r}")
        if zeros not in (None, *ZEROS):
            raise DepthImageError(f"what zeros mean must be one of {', '.join(ZEROS)}, got {zeros!r}")
        self.intrinsics, self.camera, self.kind, self.units, self.zeros = intrinsics, camera, kind, units, zeros
        check_field_of_view(intrinsics, camera)
        u_edges, w_edges = depth.image_edges(camera, camera.grid_rows, camera.grid_cols)
        u, w = intrinsics.slopes()
        self.col_bands = _bands(u, u_edges, "horizontal", 1.0 / intrinsics.fx)
        self.row_bands = _bands(w, w_edges, "vertical", 1.0 / intrinsics.fy)
        (c0, c1), (r0, r1) = self.col_bands, self.row_bands
        self._rows = slice(int(r0[0]), int(r1[-1]))  # the pixels any cell reads
        self._cols = slice(int(c0[0]), int(c1[-1]))
        self._row_slices = [slice(int(a - r0[0]), int(b - r0[0])) for a, b in zip(r0, r1)]
        self._col_slices = [slice(int(a - c0[0]), int(b - c0[0])) for a, b in zip(c0, c1)]
        self._scale = None
        if kind == "ray":  # planar = ray distance * cos(angle to the optical axis)
            uu, ww = u[self._cols][None, :], w[self._rows][:, None]
            self._scale = (1.0 / np.sqrt(1.0 + uu * uu + ww * ww)).astype(np.float32)
        self._range = np.float32(camera.depth_range)

    def validate(self, image) -> np.ndarray:
        """``image`` as float metres (``inf``: nothing within range) if it is float metres or
        millimetres (``units``) or ``uint16`` millimetres (0 = no data) of this camera's shape,
        without NaN, negative values or all zero, with zeros only as ``zeros`` says and units that
        look like the ones it is read in (decided on the whole image); else :class:`DepthImageError`
        naming what is wrong and the setting that reads it."""
        image = np.asarray(image)
        shape = (self.intrinsics.height, self.intrinsics.width)
        if image.shape != shape:
            raise DepthImageError(f"the depth image is {' x '.join(map(str, image.shape)) or 'a scalar'}; this camera's "
                                  f"is {shape[0]} x {shape[1]} (height x width)")
        if image.dtype == np.uint16:
            if self.units == "m":
                raise DepthImageError("the depth image is 16-bit, which is millimetres (as ZED and RealSense save depth): "
                                      "units='m' (--units m) is for float images")
            if self.zeros == "obstacle":
                raise DepthImageError("a 16-bit depth image's 0 means no data (ZED, RealSense): zeros='obstacle' "
                                      "(--zeros obstacle) is for float images")
            if not image.any():
                raise DepthImageError("the 16-bit depth image is all zero (no data anywhere): an empty or invalid frame")
            return millimetres_to_metres(image)
        if not np.issubdtype(image.dtype, np.floating):
            raise DepthImageError(f"the depth image is {image.dtype}: pass float metres, or uint16 millimetres "
                                  "(0 = no data, as a 16-bit PNG)")
        lo = image.min()  # NaN propagates
        if np.isnan(lo):
            raise DepthImageError(f"the depth image has {int(np.isnan(image).sum())} NaN pixels; map unknown pixels to a "
                                  "depth first (inf: nothing seen; 0 with zeros='obstacle': too close)")
        if lo < 0:
            raise DepthImageError(f"the depth image has {int((image < 0).sum())} negative pixels (min {lo}); depths are "
                                  ">= 0 (map 'too close' to 0 with zeros='obstacle')")
        hi = image.max()
        if hi == 0:
            raise DepthImageError("the depth image is all zero: an empty or invalid frame")
        zero_pixels = int(np.count_nonzero(image == 0)) if lo == 0 else 0
        if self.units is None:
            _check_metres(image, lo, hi, zero_pixels if self.zeros is None else 0)
        if self.units == "mm":
            image = image.astype(np.float32) / np.float32(1000.0)
        if zero_pixels and self.zeros is None:
            raise DepthImageError(f"the float depth image has {zero_pixels:,} pixels ({zero_pixels / image.size:.1%}) at "
                                  "exactly 0, which no depth camera measures: no data (a millimetre image divided by 1000 "
                                  "keeps its no-data zeros) or 'too close'? pass zeros='no-data' (--zeros no-data) to read "
                                  "them as nothing within range, or zeros='obstacle' (--zeros obstacle) as something at "
                                  "the camera")
        if zero_pixels and self.zeros == "no-data":
            image = np.where(image == 0, np.asarray(np.inf, image.dtype), image)
        return image

    def closest(self, image) -> np.ndarray:
        """Closest planar depth per cell (grid_rows, grid_cols), metres (inf where the image holds none), of
        the image :meth:`validate` reads."""
        image = self.validate(image)
        sub = image[self._rows, self._cols]
        if self._scale is not None:
            sub = sub * self._scale
        rows = np.stack([sub[r].min(axis=0) for r in self._row_slices])  # (5, cols): contiguous row blocks
        return np.stack([rows[:, c].min(axis=1) for c in self._col_slices], axis=1).astype(np.float32)


    def __call__(self, image) -> np.ndarray:
        """The depth features (grid_rows * grid_cols,) float32, row-major (the env's ``encode_depth``)."""
        closest = self.closest(image).reshape(-1)
        r = self._range
        return np.where(closest <= r, (r - closest) / r, np.float32(0.0)).astype(np.float32)


def _check_metres(image: np.ndarray, lo, hi, zero_pixels: int) -> None:
    """``DepthImageError`` if the float image ``image`` (``lo``/``hi`` its minimum and maximum, NaN
    and negatives already refused) looks like millimetres taken for metres: a finite pixel beyond
    :data:`MAX_FINITE_DEPTH` or a nearest nonzero pixel beyond :data:`MIN_NEAREST_DEPTH`."""
    far = hi if np.isfinite(hi) else np.max(image, where=np.isfinite(image), initial=0.0)
    near = lo if lo > 0 else np.min(image, where=image > 0, initial=np.inf)
    if far > MAX_FINITE_DEPTH:
        why = f"a pixel reads {far:g}, a finite depth beyond {MAX_FINITE_DEPTH:g} m"
    elif np.isfinite(near) and near > MIN_NEAREST_DEPTH:
        why = f"its nearest pixel reads {near:g}, beyond {MIN_NEAREST_DEPTH:g} m"
    else:
        return
    zeros = (f" (with zeros='no-data', --zeros no-data, if its {zero_pixels:,} zero pixels mean no data)"
             if zero_pixels else "")
    raise DepthImageError(f"the float depth image looks like millimetres: {why}; read it with units='mm' "
                          f"(--units mm){zeros}, or units='m' (--units m) if it is metres")


def _wrap(a):
    """The env's ``wrap_angle`` in float32: to [-pi, pi)."""
    pi = np.float32(np.pi)
    return (a + pi) % (np.float32(2) * pi) - pi


def state_features(xy, yaw, goal, speed, yaw_rate, goal_distance: float = features.GOAL_DISTANCE) -> np.ndarray:
    """The four state features (4,) float32 from odometry, as the env's ``observation``.

    ``xy``, ``goal`` (2,) world metres; ``yaw`` heading (rad, counter-clockwise from +x);
    ``speed`` planar speed (m/s); ``yaw_rate`` (rad/s, counter-clockwise positive).  Returns
    ``2D Distance`` (over ``goal_distance``), ``Relative Yaw`` (over pi, positive = the goal is
    to the right), ``Velocity`` (over V_MAX), ``Yaw Rate`` (over OMEGA_MAX, positive = right).
    """
    f32 = np.float32
    xy, goal = np.asarray(xy, f32).reshape(2), np.asarray(goal, f32).reshape(2)
    d = goal - xy
    bearing = np.arctan2(d[1], d[0])
    theta = -_wrap(bearing - f32(yaw))
    out = np.array([np.sqrt(d[0] * d[0] + d[1] * d[1]) / f32(goal_distance), theta / f32(np.pi),
                    abs(f32(speed)) / f32(features.V_MAX), -f32(yaw_rate) / f32(features.OMEGA_MAX)], f32)
    return out


def observation(grid: DepthGrid, image, goal, xy, yaw, speed, yaw_rate,
                goal_distance: float = features.GOAL_DISTANCE) -> np.ndarray:
    """The features (F,) float32 in the order of ``grid.camera.layout.names``."""
    return np.concatenate([grid(image), state_features(xy, yaw, goal, speed, yaw_rate, goal_distance)])
