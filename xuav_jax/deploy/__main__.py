"""``python -m xuav_jax.deploy --replay runs/eval/suburban/episodes.npz``: depth images in, commands and explanations out.

Three modes:

* ``--replay REC``: renders the depth frames a camera would have seen at the recorded poses of
  ``python -m xuav_jax.eval``'s recording (MuJoCo's offscreen renderer, 1280 x 720 at the env
  camera's 110 x 70 deg by default: ZED 2-like), feeds them with the recorded goal and odometry
  at camera rate (10 Hz; ``--fast``: as fast as they come) and prints each command with the
  explanation of the window of the last 5 frames.  The summary times image -> features ->
  policy -> explanation per frame (median, p99) and its throughput; rendering is the sensor's
  job and is timed apart.  ``--out FILE.json`` keeps the figures.
* ``--check``: flies the shipped policy and compares the features of rendered images with
  the env's exact camera at every ``--every``-th pose (:mod:`xuav_jax.deploy.check`);
  ``--out FILE.json`` keeps the measurement, with the command that made it.
* ``--image FILE --goal X,Y --odometry X,Y,YAW,SPEED,YAW_RATE``: one depth image
  (``--resolution``, ``--intrinsics``, ``--kind planar|ray``) -> the features, the command and the
  explanation of that one frame (``--out FILE.json`` keeps them).  FILE is a 16-bit PNG of
  millimetres with 0 = no data (read as nothing within range), as ZED and RealSense tools save
  depth, or a ``.npy`` of uint16 millimetres or of float metres (inf = nothing within range).
  A float image that holds zeros is refused unless ``--zeros no-data`` (nothing within range) or
  ``--zeros obstacle`` (something at the camera) says what they are; one that looks like
  millimetres is refused unless ``--units mm`` (or ``--units m``) says what it is.  An image
  whose size is not ``--resolution`` (default 1280x720) is refused naming the flag.  Negative
  coordinates may follow the flag (``--goal -118,-20``).

Odometry is in the env's frame: metres, heading and yaw rate counter-clockwise (radians,
rad/s), planar speed in m/s.  The policy's card must record this env's camera and goal
distance (``--env.camera.fov_h_deg V`` or ``--set env.camera.fov_h_deg=V`` changes this env's).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.cli import OneLineParser
from xuav_jax.deploy import UNITS, ZEROS
from xuav_jax.errors import UsageError
from xuav_jax.explain import attribution
from xuav_jax.explain.attribution import DEFAULT_METHOD
from xuav_jax.files import portable, remove_stale_temps, writable_file
from xuav_jax.scenes.layout import WORKSPACE_HALF
from xuav_jax.sim.features import OMEGA_MAX, V_MAX

OWN = {"env.scene": "the recording (--replay) or --scenes (--check)", "env.scene_seed": "the recording (--replay)"}


POSITION_BOUND = 2 * WORKSPACE_HALF
"""|x|, |y| of a position or goal in metres: twice the scenes' half-width (150 m), beyond which no scene reaches"""
ODOMETRY_BOUNDS = ((-POSITION_BOUND, POSITION_BOUND), (-POSITION_BOUND, POSITION_BOUND), (-100.0, 100.0),
                   (0.0, 2 * V_MAX), (-2 * OMEGA_MAX, 2 * OMEGA_MAX))
"""x, y (m), heading (rad), planar speed (m/s: twice the vehicle's 8), yaw rate (rad/s: twice its 80 deg/s)"""
DEFAULT_RESOLUTION = (1280, 720)
"""--resolution's default: a ZED 2-like 720p image spanning the env camera's field of view"""
RATE_BOUNDS = (0.5, 1000.0)
"""--rate in Hz: a frame at least every 2 s, at most 1000 a second"""


def _numbers(count: int, what: str, bounds=None):
    def parse(text: str) -> list[float]:
        import math

        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{what} must be {count} comma-separated finite numbers, got {text!r}")
        for i, (v, (lo, hi)) in enumerate(zip(values, bounds or ())):
            if not lo <= v <= hi:
                raise argparse.ArgumentTypeError(f"{what}: value {i + 1} ({v:g}) must be in [{lo:g}, {hi:g}]")
        return values
    return parse


def _rate(text: str) -> float:
    v = cli.number(0.0, "--rate", inclusive=False)(text)
    if not RATE_BOUNDS[0] <= v <= RATE_BOUNDS[1]:
        raise argparse.ArgumentTypeError(f"--rate must be in [{RATE_BOUNDS[0]:g}, {RATE_BOUNDS[1]:g}] Hz, got {text!r}")
    return v


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m xuav_jax.deploy", description="Depth images in, commands and explanations out.",
                      formatter_class=argparse.RawDescriptionHelpFormatter,
                      epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--replay", metavar="REC", help="an episodes.npz of python -m xuav_jax.eval to replay as camera frames")
    mode.add_argument("--check", action="store_true", help="measure rendered-image features against the env's exact camera")
    mode.add_argument("--image", metavar="FILE", help="one depth image to fly on: a 16-bit PNG of millimetres "
                      "(0 = no data: nothing within range, as ZED and RealSense save depth), or a .npy of float metres "
                      "(inf = nothing within range) or uint16 millimetres")
    p.add_argument("--out", default=None, help="write the figures (--replay, --check) or the frame (--image) to this JSON file")
    p.add_argument("--resolution", type=cli.width_height("--resolution", 5, 16384), default=None, metavar="WxH",
                   help="the depth camera's image size (default 1280x720, spanning the env camera's field of view)")
    p.add_argument("--intrinsics", type=_numbers(4, "--intrinsics"), default=None, metavar="FX,FY,CX,CY",
                   help="pinhole intrinsics in pixels (default: a centred camera spanning the env's field of view)")
    p.add_argument("--kind", choices=("planar", "ray"), default="planar",
                   help="--image holds planar (z-buffer, as ZED and MuJoCo give) or ray depth")
    p.add_argument("--units", choices=UNITS, default=None,
                   help="--image: a float image's units (default metres; one that looks like millimetres is refused)")
    p.add_argument("--zeros", choices=ZEROS, default=None,
                   help="--image: what a float image's zeros mean: no-data (nothing within range, as a 16-bit image's) "
                        "or obstacle (something at the camera); a float image with zeros is refused without it")
    p.add_argument("--goal", type=_numbers(2, "--goal", ODOMETRY_BOUNDS[:2]), default=None, metavar="X,Y",
                   help=f"--image: the goal (m, each within +-{POSITION_BOUND:g})")
    p.add_argument("--odometry", type=_numbers(5, "--odometry", ODOMETRY_BOUNDS), default=None, metavar="X,Y,YAW,SPEED,YAW_RATE",
                   help=f"--image: position (m, within +-{POSITION_BOUND:g}), heading (rad, ccw, within +-100), planar speed "
                        f"(m/s, 0..{2 * V_MAX:g}), yaw rate (rad/s, ccw, within +-{2 * OMEGA_MAX:.2f})")
    p.add_argument("--episodes", type=cli.int_list, default=None,
                   help="--replay: episode indices (default 0); --check: how many episodes per scene (default 4)")
    p.add_argument("--frames", type=cli.integer(1, None, "--frames"), default=None,
                   help="--replay: at most this many frames of each episode (default: all)")
    p.add_argument("--every", type=cli.integer(1, None, "--every"), default=5, help="--check: every N-th pose (default 5)")
    p.add_argument("--scenes", default="suburban,urban", help="--check: comma-separated scenes (default suburban,urban)")
    p.add_argument("--rate", type=_rate, default=10.0,
                   help=f"--replay: camera rate in Hz, {RATE_BOUNDS[0]:g}..{RATE_BOUNDS[1]:g} (default 10, the paper's)")
    p.add_argument("--fast", action="store_true", help="--replay: feed frames as fast as possible, not at --rate")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the recording's, else the shipped one)")
    cli.add_attribution_arguments(p, attribution, None, method_note="; --image: gradient, the paper's, which needs no reference",
                                  reference_note="; --image: vacant or the values")
    p.add_argument("--window-size", type=cli.window_size, default=5,
                   help="frames per explained window (default 5 = 0.5 s at 10 Hz)")
    p.add_argument("--seed", type=cli.seed, default=0, help="--check: seed of the flights")
    p.add_argument("--gl", default="egl", help="offscreen OpenGL backend (egl, osmesa)")
    p.add_argument("--quiet", action="store_true", help="no per-frame lines")
    from xuav_jax.config import Config

    cli.add_config_arguments(p, Config(), own=OWN)
    return p


def _env_config(args, **fields):
    """The env config of ``fields`` (a replayed recording's scene) with the command line's
    ``--set env.*`` and ``--env.*`` settings; ``UsageError`` for a bad one."""
    from xuav_jax.config import Config
    from xuav_jax.sim.env import EnvConfig

    return cli.configured(args, Config(env=EnvConfig(**fields))).env


COORDINATE_FLAGS = ("--goal", "--odometry", "--intrinsics")
"""flags whose value is comma-separated numbers, which may start with a minus sign"""
_NUMBERS = re.compile(r"^-[0-9.]+([eE][-+]?[0-9]+)?(,[-+]?[0-9.]+([eE][-+]?[0-9]+)?)*$")


def joined_numbers(argv: list[str]) -> list[str]:
    """``argv`` with ``--goal -118,-20`` written ``--goal=-118,-20`` (argparse takes a value
    that starts with a minus and holds a comma for a flag) for :data:`COORDINATE_FLAGS`."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in COORDINATE_FLAGS and i + 1 < len(argv) and _NUMBERS.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return cli.main(_run, build_parser(), joined_numbers(argv))


def _run(args) -> int:
    out = writable_file(args.out) if args.out else None
    command = cli.command("xuav_jax.deploy", args)
    if not args.image and (args.units or args.zeros):
        raise UsageError("--units and --zeros describe the file of --image (rendered frames are float metres, inf for nothing)")
    if args.check:
        return _check(args, out, command)
    if args.replay:
        return _replay(args, out, command)
    return _image(args, out, command)


def _intrinsics(args, camera):
    from xuav_jax.deploy import Intrinsics

    w, h = args.resolution or DEFAULT_RESOLUTION
    if args.intrinsics:
        fx, fy, cx, cy = args.intrinsics
        if fx <= 0 or fy <= 0:
            raise UsageError(f"--intrinsics: focal lengths must be > 0 pixels, got {fx}, {fy}")
        return Intrinsics(w, h, fx, fy, cx, cy)
    return Intrinsics.from_fov(w, h, camera.fov_h_deg, camera.fov_v_deg)


def _policy(args, env_config, recorded: str | None = None):
    """``(policy_fn, path)`` of ``--checkpoint`` (else the policy the recording names, by its portable
    name, if it exists, else the shipped one), its card's contract checked against this env's."""
    from xuav_jax.flight.policy import default_policy
    from xuav_jax.sac import load_policy
    from xuav_jax.sim import features

    from xuav_jax.files import locate

    named = locate(recorded) if recorded else None
    path = args.checkpoint or (str(named) if named is not None and named.is_file() else str(default_policy()))
    if not Path(path).is_file():
        raise UsageError(f"checkpoint {path} does not exist")
    fn, _ = load_policy(path, action_size=features.NUM_ACTIONS, contract=env_config.contract)
    return fn, path


def _reference(text: str, rec: dict | None, layout):
    """The attribution reference (F,): ``mean`` or ``vacant`` of the recording ``rec``, or F numbers."""
    from xuav_jax.explain.sources import parse_reference

    return parse_reference(text, rec, layout)


def _write(out: Path | None, payload: dict) -> None:
    if out is None:
        return
    from xuav_jax.files import atomic_write_bytes

    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out)
    atomic_write_bytes(out, (json.dumps(payload, indent=2) + "\n").encode())
    print(f"(wrote {out})")


def _progress_line(text: str, end: bool = False) -> None:
    """One progress line: rewritten in place on a terminal, else printed when it ends."""
    if sys.stderr.isatty():
        print("\r" + text, end="\n" if end else "", file=sys.stderr, flush=True)
    elif end:
        print(text, file=sys.stderr, flush=True)


def _check(args, out, command: str) -> int:
    from xuav_jax import machine
    from xuav_jax.deploy.check import measure
    from xuav_jax.flight.policy import default_policy
    from xuav_jax.sac import load_policy_params
    from xuav_jax.scenes.layout import SCENE_KINDS
    from xuav_jax.sim import features

    scenes = [s for s in args.scenes.split(",") if s]
    bad = [s for s in scenes if s not in SCENE_KINDS]
    if bad or not scenes:
        raise UsageError(f"--scenes takes scenes from {', '.join(SCENE_KINDS)}, got {args.scenes!r}")
    episodes = (args.episodes or [4])[0]
    if len(args.episodes or [4]) != 1 or episodes < 1 or episodes > cli.MAX_EPISODES:
        raise UsageError(f"--check --episodes takes one count in [1, {cli.MAX_EPISODES}]")
    config = _env_config(args)
    path = args.checkpoint or str(default_policy())
    if not Path(path).is_file():
        raise UsageError(f"checkpoint {path} does not exist")
    load_policy_params(path, action_size=features.NUM_ACTIONS, contract=config.contract)  # a policy of another contract: now
    intr = _intrinsics(args, config.camera)
    print(f"check: {episodes} episodes per scene of {', '.join(scenes)}, every {args.every}th pose, "
          f"{intr.width}x{intr.height} depth images ...", file=sys.stderr)
    t0 = time.perf_counter()
    result = measure(scenes, episodes, args.every, args.seed, intr, path, args.gl, env_config=config,
                     progress=None if args.quiet else
                     lambda s, n, total: _progress_line(f"check: {s} pose {n}/{total}", n == total))
    o = result["overall"]
    print(f"{o['cells']} cells at {sum(s['poses'] for s in result['scenes'].values())} poses: {o['within_0_1m']:.2%} within "
          f"0.1 m of the env's exact camera (bar 99%), error p99 {o['error_p99_m']:.3f} m, max {o['error_max_m']:.3f} m; "
          f"{o['vacant_within_10m']} of {o['cells_within_10m']} cells under 10 m read vacant (bar 0): "
          f"{'passes' if o['passes'] else 'FAILS'}")
    _write(out, {"command": command, **result, "seconds": round(time.perf_counter() - t0, 1),
                 "machine": machine.fingerprint(), "note": "rendered and measured on the project's 2-core CPU, shared"})
    return 0 if o["passes"] else 1


def _replay(args, out, command: str) -> int:
    import numpy as np

    from xuav_jax import machine
    from xuav_jax.deploy import DepthGrid
    from xuav_jax.deploy.pilot import Pilot
    from xuav_jax.deploy.render import DepthRenderer, scene_spec
    from xuav_jax.explain.attribution import get_method
    from xuav_jax.flight import recording
    from xuav_jax.flight.policy import digest
    from xuav_jax.sim import features

    rec = recording.read(args.replay)
    if str(rec.get("policy", "sac")) != "sac":
        raise UsageError(f"recording {args.replay} is of the {rec['policy']} policy; replay one of the SAC policy")
    scene = str(rec.get("scene", "suburban"))
    seed = int(rec.get("scene_seed", -1))
    n = rec["obs"].shape[1]
    episodes = args.episodes or [0]
    if max(episodes) >= n:
        raise UsageError(f"episode {max(episodes)} is not in {args.replay} (episodes 0..{n - 1})")
    config = _env_config(args, scene=scene, scene_seed=None if seed < 0 else seed)
    recording.check_layout(rec, config.camera.layout, args.replay)
    method = get_method(args.method or DEFAULT_METHOD)
    reference = _reference(args.reference, rec, config.camera.layout) if method.uses_reference else None
    policy_fn, path = _policy(args, config, str(rec.get("checkpoint", "")) or None)
    intr = _intrinsics(args, config.camera)
    grid = DepthGrid(intr, config.camera)
    renderer = DepthRenderer(scene_spec(scene, None if seed < 0 else seed), intr, config.camera, args.gl)
    pilot = Pilot(policy_fn, grid, reference, method.name, args.window_size, config.goal_distance)
    pace = None if args.fast else 1.0 / args.rate
    rate = "as fast as possible" if pace is None else f"at {args.rate:g} Hz"
    latency, render_s, parts, late, action_gap, obs_gap = [], [], {"features": [], "policy": [], "explanation": []}, 0, [], []
    t_start = time.perf_counter()
    for k in episodes:
        length = int(rec["length"][k]) if args.frames is None else min(args.frames, int(rec["length"][k]))
        print(f"replay: {scene} episode {k} ({length} frames, {intr.width}x{intr.height} depth, {method.name}) {rate}",
              file=sys.stderr, flush=True)
        pilot.reset()
        tick = time.perf_counter()
        for t in range(length):
            obs_rec = rec["obs"][t, k]
            t0 = time.perf_counter()
            image = renderer(rec["xy"][t, k], rec["yaw"][t, k])
            t1 = time.perf_counter()
            frame = pilot(image, rec["goal"][k], rec["xy"][t, k], rec["yaw"][t, k],
                          obs_rec[features.VELOCITY] * features.V_MAX, -obs_rec[features.YAW_RATE] * features.OMEGA_MAX)
            t2 = time.perf_counter()
            render_s.append(t1 - t0)
            latency.append(t2 - t1)
            for key, v in frame.seconds.items():
                parts[key].append(v)
            action_gap.append(float(np.abs(frame.action - rec["action"][t, k]).max()))
            cells = slice(0, config.camera.layout.num_depth)
            obs_gap.append(float(np.abs(frame.obs[cells] - obs_rec[cells]).max()) * config.camera.depth_range)
            if not args.quiet:
                print(frame.line(), flush=True)
            if pace is not None:
                tick += pace
                wait = tick - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                else:
                    late += 1
    wall = time.perf_counter() - t_start
    renderer.close()
    ms = lambda xs: {"median": 1e3 * float(np.median(xs)), "p99": 1e3 * float(np.quantile(xs, 0.99)),  # noqa: E731
                     "max": 1e3 * float(np.max(xs))}
    frames = len(latency)
    summary = {
        "frames": frames, "episodes": episodes, "scene": scene, "recording": portable(args.replay), "checkpoint": portable(path),
        "checkpoint_sha256": digest(path),
        "camera": {"width": intr.width, "height": intr.height, "fov_deg": list(intr.fov_deg()), "depth": "planar"},
        "method": method.name, "window": args.window_size, "paced_hz": None if pace is None else args.rate,
        "latency_ms": ms(latency), "latency_parts_ms": {k: ms(v) for k, v in parts.items()},
        "throughput_hz": frames / float(np.sum(latency)),
        "render_ms": ms(render_s), "with_render_hz": frames / float(np.sum(latency) + np.sum(render_s)),
        "frames_late": late, "wall_s": round(wall, 2),
        "action_gap_vs_recording": _spread(action_gap), "depth_gap_m_vs_recording": _spread(obs_gap),
        "frames_with_every_cell_within_0_1m": float(np.mean(np.asarray(obs_gap) <= 0.1)),
    }
    lat = summary["latency_ms"]
    print(f"{frames} frames: image -> features -> policy -> explanation {lat['median']:.2f} ms median, {lat['p99']:.2f} ms p99, "
          f"{summary['throughput_hz']:.0f} frames/s; rendering the frame (the sensor's job) "
          f"{summary['render_ms']['median']:.0f} ms "
          f"median; the recorded flight's actions within {summary['action_gap_vs_recording']['median']:.4f} (median), "
          f"{summary['action_gap_vs_recording']['p99']:.3f} (p99)"
          + ("" if pace is None else f"; {late} frames missed the {args.rate:g} Hz tick"))
    _write(out, {"command": command, **summary, "machine": machine.fingerprint(),
                 "note": "measured on the project's 2-core CPU while other developers shared it"})
    return 0


def _spread(xs) -> dict:
    import numpy as np

    return {"median": float(np.median(xs)), "p99": float(np.quantile(xs, 0.99)), "max": float(np.max(xs))}


def _image(args, out, command: str) -> int:
    from xuav_jax.deploy import DepthGrid, read_depth_image
    from xuav_jax.deploy.pilot import Pilot
    from xuav_jax.explain.attribution import get_method
    from xuav_jax.flight.policy import digest

    if args.goal is None or args.odometry is None:
        raise UsageError("--image needs --goal X,Y and --odometry X,Y,YAW,SPEED,YAW_RATE")
    config = _env_config(args)
    method = get_method(args.method or "gradient")
    reference = None
    if method.uses_reference:
        if args.reference == "mean":
            raise UsageError(f"--image has no recording to take a mean of: pass --reference with "
                             f"{config.camera.layout.num_features} values, or vacant "
                             f"(all zero), for --method {method.name}")
        reference = _reference(args.reference, None, config.camera.layout)
    image = read_depth_image(args.image)
    _check_size(image.shape, args)
    grid = DepthGrid(_intrinsics(args, config.camera), config.camera, args.kind, args.units, args.zeros)
    grid.validate(image)  # its refusals before the policy loads and compiles; the pilot reads the file's image
    policy_fn, path = _policy(args, config)
    pilot = Pilot(policy_fn, grid, reference, method.name, 1, config.goal_distance)
    x, y, yaw, speed, yaw_rate = args.odometry
    frame = pilot(image, args.goal, (x, y), yaw, speed, yaw_rate)
    names = config.camera.layout.names
    print("features: " + ", ".join(f"{n} {v:.3f}" for n, v in zip(names, frame.obs)))
    print(f"command: {frame.velocity:.2f} m/s, {frame.yaw_rate_deg:+.1f} deg/s (positive = right)")
    for line in frame.explanation.lines:
        print(line)
    _write(out, {"command": command, "image": portable(args.image), "resolution": [grid.intrinsics.width, grid.intrinsics.height],
                 "kind": args.kind, "units": args.units, "zeros": args.zeros, "goal": args.goal, "odometry": args.odometry,
                 "features": {n: float(v) for n, v in zip(names, frame.obs)}, "action": [float(a) for a in frame.action],
                 "velocity_m_s": frame.velocity, "yaw_rate_deg_s": frame.yaw_rate_deg, "method": method.name,
                 "explanation": list(frame.explanation.lines), "checkpoint": portable(path), "checkpoint_sha256": digest(path)})
    return 0


def _check_size(shape: tuple, args) -> None:
    """``UsageError`` naming ``--resolution`` (and ``--intrinsics``) unless the image read for
    ``--image`` is ``--resolution``'s size (``shape`` height x width)."""
    w, h = args.resolution or DEFAULT_RESOLUTION
    if len(shape) != 2 or tuple(shape) == (h, w):
        return  # a wrong rank is the depth image's own refusal
    said = f"--resolution {w}x{h}" + (" (its default)" if args.resolution is None else "")
    calibration = "" if args.intrinsics else (
        ", and --intrinsics FX,FY,CX,CY from the camera's calibration (without them the image is taken to span "
        "the env camera's field of view)")
    raise UsageError(f"the depth image is {shape[1]}x{shape[0]} (width x height) but {said}: pass --resolution "
                     f"{shape[1]}x{shape[0]}{calibration}")


if __name__ == "__main__":
    sys.exit(main())
