"""A depth image in, a command and its explanation out (issue 26 item 5): the features of an image
match the env's, on synthetic images and on MuJoCo's rendered ones; bad images and cards are refused."""

import json

import numpy as np
import pytest

from xuav_jax.deploy import DepthGrid, DepthImageError, Intrinsics, state_features
from xuav_jax.sim import depth, features

ZED = Intrinsics.from_fov(1280, 720)


def _pixel(k: Intrinsics, u: float, w: float) -> tuple[int, int]:
    """The pixel (row, col) whose centre ray is nearest slope ``y / x = u``, ``z / x = w``."""
    return int(round(k.cy - w * k.fy)), int(round(k.cx - u * k.fx))


def test_state_features_are_the_envs(suburban_env):
    import jax
    import jax.numpy as jnp

    observation = jax.jit(suburban_env.observation)  # 200 poses: one compilation, not 200 eager passes
    rng = np.random.default_rng(0)
    for _ in range(200):
        xy, goal = rng.uniform(-150, 150, 2).astype(np.float32), rng.uniform(-150, 150, 2).astype(np.float32)
        yaw, speed, rate = rng.uniform(-4, 4), rng.uniform(0, 8), rng.uniform(-1.4, 1.4)
        v = speed * np.array([np.cos(yaw + 0.3), np.sin(yaw + 0.3)])  # any direction: the feature is the norm
        env_obs = observation(jnp.zeros(25), jnp.asarray(xy), jnp.float32(yaw),
                              jnp.asarray([v[0], v[1], rate], jnp.float32), jnp.asarray(goal))
        np.testing.assert_allclose(state_features(xy, yaw, goal, speed, rate), np.asarray(env_obs)[25:], atol=2e-6)


def test_one_near_pixel_marks_its_cell_only():
    """An image at 30 m with one pixel at 5 m: that cell reads (20 - 5) / 20, the rest vacant;
    the env's cells are equiangular in azimuth, not equal in pixels."""
    grid = DepthGrid(ZED)
    u_edges, w_edges = depth.image_edges(depth.CameraConfig(), 5, 5)
    assert [s.stop - s.start for s in grid._col_slices] == [349, 205, 176, 205, 349]
    for cell in (0, 7, 12, 24):
        r, c = divmod(cell, 5)
        u, w = np.tan((np.arctan(u_edges[c]) + np.arctan(u_edges[c + 1])) / 2), (w_edges[r] + w_edges[r + 1]) / 2
        image = np.full((720, 1280), 30.0, np.float32)
        image[_pixel(ZED, u, w)] = 5.0
        f = grid(image)
        assert f[cell] == pytest.approx(0.75) and np.count_nonzero(f) == 1, (cell, f)
    image = np.full((720, 1280), np.inf, np.float32)
    assert not grid(image).any()  # inf = nothing within range


def test_a_pixel_on_a_cell_edge_counts_on_both_sides():
    u_edges, _ = depth.image_edges(depth.CameraConfig(), 5, 5)
    grid = DepthGrid(ZED)
    image = np.full((720, 1280), np.inf, np.float32)
    image[360, int(np.floor(ZED.cx - u_edges[2] * ZED.fx + 0.5))] = 12.0  # the pixel whose footprint holds the 11 deg edge
    f = grid(image).reshape(5, 5)
    assert np.count_nonzero(f) == 2 and f[2, 1] == f[2, 2] == pytest.approx(0.4)


def test_ray_depth_is_converted_to_planar():
    rng = np.random.default_rng(1)
    planar = rng.uniform(1.0, 25.0, (720, 1280)).astype(np.float32)
    u, w = ZED.slopes()
    ray = planar * np.sqrt(1 + u[None, :] ** 2 + w[:, None] ** 2)
    np.testing.assert_allclose(DepthGrid(ZED, kind="ray")(ray), DepthGrid(ZED)(planar), atol=2e-6)


@pytest.mark.parametrize("image, message", [
    (np.ones((360, 640), np.float32), "is 360 x 640; this camera's is 720 x 1280"),
    (np.ones((720, 1280), np.int32), "int32: pass float metres, or uint16 millimetres (0 = no data"),
    (np.zeros((720, 1280), np.uint16), "16-bit depth image is all zero (no data anywhere)"),
    (np.where(np.eye(720, 1280, dtype=bool), np.nan, 5.0).astype(np.float32), "720 NaN pixels"),
    (np.full((720, 1280), -np.inf, np.float32), "negative pixels"),
    (np.zeros((720, 1280), np.float32), "all zero"),
    (np.full((720, 1280), 4500.0, np.float32), "looks like millimetres: a pixel reads 4500, a finite depth beyond 1000 m"),
    (np.where(np.eye(720, 1280, dtype=bool), 0.0, 4500.0).astype(np.float32), "(with zeros='no-data', --zeros no-data, if its 720"),
    (np.full((720, 1280), 650.0, np.float32), "looks like millimetres: its nearest pixel reads 650, beyond 100 m"),
    (np.where(np.eye(720, 1280, dtype=bool), 0.0, 5.0).astype(np.float32), "has 720 pixels (0.1%) at exactly 0"),
], ids=["shape", "integer", "no-data", "nan", "negative", "zero", "millimetres", "millimetres-with-holes",
        "millimetres-all-within-1m", "holes"])
def test_bad_images_are_refused(image, message):
    with pytest.raises(DepthImageError, match=None) as e:
        DepthGrid(ZED)(image)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_cameras_that_cannot_give_the_grid_are_refused():
    with pytest.raises(DepthImageError, match="too coarse"):
        DepthGrid(Intrinsics.from_fov(6, 720))
    wide = Intrinsics.from_fov(1600, 900, 130.0, 90.0)  # wider than the env's camera: the extra pixels are ignored
    grid = DepthGrid(wide)
    assert grid._cols.start > 0 and grid._rows.start > 0


def test_a_narrower_camera_is_refused_with_the_training_command_for_it():
    """A RealSense-like 640 x 480 at 80 deg (square pixels: 64.4 deg vertically) is refused in degrees:
    what it covers, what the policy needs, and the train flags of a policy for it, which parse and
    give a camera this image covers."""
    from xuav_jax import cli, tree
    from xuav_jax.config import Config
    from xuav_jax.train import build_parser

    realsense = Intrinsics.from_fov(640, 480, 80.0, 64.4)
    with pytest.raises(DepthImageError) as e:
        DepthGrid(realsense)
    message = str(e.value)
    assert "\n" not in message and "covers 80.0 x 64.4 deg" in message and "needs 110 x 70 deg" in message
    flags = message.split("python -m xuav_jax.train ")[1].split(",")[0].split()
    assert flags == ["--env.camera.fov_h_deg", "80", "--env.camera.fov_v_deg", "64.4"]
    camera = cli.configured(build_parser().parse_args(flags), Config()).env.camera
    assert (camera.fov_h_deg, camera.fov_v_deg) == (80.0, 64.4) and tree.get(Config(), "env.camera.fov_h_deg") == 110.0
    assert DepthGrid(realsense, camera)._cols == slice(0, 640)
    off_centre = Intrinsics(640, 480, realsense.fx, realsense.fy, realsense.cx + 20, realsense.cy)  # less on its right
    with pytest.raises(DepthImageError, match=r"covers 76\.\d x 64\.4 deg"):
        DepthGrid(off_centre, camera)
    with pytest.raises(DepthImageError, match="train a policy for this camera with python -m xuav_jax.train --env.camera.fov_v_deg 60,"):
        DepthGrid(Intrinsics.from_fov(1280, 720, 110.0, 60.0))  # only the narrower side needs a flag


def test_a_card_must_match_the_env():
    """The deploy camera's field of view and the goal distance are the card's (checked at the load)."""
    import dataclasses

    from xuav_jax.flight.policy import default_policy
    from xuav_jax.sac import ContractMismatchError
    from xuav_jax.sac.checkpoint import check_contract
    from xuav_jax.sim.env import EnvConfig

    card = json.loads(default_policy().with_suffix(".json").read_text())
    check_contract("the policy", card, EnvConfig().contract)
    other = EnvConfig(camera=dataclasses.replace(EnvConfig().camera, fov_h_deg=100.0))
    with pytest.raises(ContractMismatchError, match=r"env.camera.fov_h_deg 110.0 but the environment has 100.0"):
        check_contract("the policy", card, other.contract)
    with pytest.raises(ContractMismatchError, match="goal_distance"):
        check_contract("the policy", card, EnvConfig(goal_distance=100.0).contract)
    check_contract("the policy", {"format": "x"}, EnvConfig().contract)  # a card without a config: the defaults


def test_the_pilot_explains_its_last_window_as_explain_does():
    from xuav_jax.deploy.pilot import Pilot
    from xuav_jax.explain import explain_window
    from xuav_jax.explain.attribution import make_attribution
    from xuav_jax.flight import policy

    fn, _ = policy.load("sac")
    k = Intrinsics.from_fov(160, 90)
    reference = np.full(29, 0.1, np.float32)
    pilot = Pilot(fn, DepthGrid(k), reference)
    rng = np.random.default_rng(2)
    frames = []
    for t in range(7):
        image = rng.uniform(3.0, 40.0, (90, 160)).astype(np.float32)
        frames.append(pilot(image, (100.0, 20.0), (t * 0.5, 0.0), 0.1 * t, 2.0 + t, 0.05 * t))
    assert [f.explanation is None for f in frames] == [True] * 4 + [False] * 3
    obs, act = np.stack([f.obs for f in frames]), np.stack([f.action for f in frames])
    np.testing.assert_allclose(act, np.asarray(fn(obs)), atol=1e-6)
    want = explain_window(make_attribution(fn, "occlusion", reference), obs, act, 2, 5)
    assert frames[-1].explanation.lines == want.lines
    np.testing.assert_allclose(frames[-1].explanation.gradients, want.gradients, atol=1e-6)
    assert frames[-1].velocity == pytest.approx((act[-1, 0] + 1) * 4.0)
    assert "steps 2-6" in frames[-1].line()


@pytest.fixture(scope="module")
def gl():
    from xuav_jax.report.video import RendererError, pick_backend

    try:
        return pick_backend(["egl", "osmesa"])
    except RendererError as e:
        pytest.skip(str(e))


def test_rendered_images_give_the_env_features(small_recording, gl):
    """MuJoCo's 1280 x 720 depth render at recorded poses against the env's exact camera (the
    recorded observation): the issue's bars at a few poses (``--check`` measures many)."""
    from xuav_jax.deploy.render import DepthRenderer, scene_spec
    from xuav_jax.flight import recording

    rec = recording.read(small_recording)
    renderer = DepthRenderer(scene_spec("suburban"), ZED, backend=gl)
    grid = DepthGrid(ZED)
    poses = [(k, t) for k in range(2) for t in range(0, int(rec["length"][k]), 40)]
    got = np.stack([grid(renderer(rec["xy"][t, k], rec["yaw"][t, k])) for k, t in poses])
    renderer.close()
    want = np.stack([rec["obs"][t, k, :25] for k, t in poses])
    err = np.abs(got.astype(np.float64) - want) * features.DEPTH_RANGE
    assert (err <= 0.1).mean() >= 0.99, err.max(axis=1)
    assert not ((features.feature_to_depth(want) < 10) & (got == 0)).any()
    assert (want > 0).sum() > 20  # the poses see obstacles


def test_an_off_centre_wider_camera_sees_the_same_cells(small_recording, gl):
    """Intrinsics are honoured: a wider image with its principal point off centre (same focal
    lengths) gives the centred camera's features."""
    from xuav_jax.deploy.render import DepthRenderer, scene_spec
    from xuav_jax.flight import recording

    rec = recording.read(small_recording)
    centred = Intrinsics.from_fov(640, 360)
    wide = Intrinsics(720, 420, centred.fx, centred.fy, centred.cx + 40 + 17, centred.cy + 30 - 11)
    got = []
    for k in (centred, wide):
        renderer, grid = DepthRenderer(scene_spec("suburban"), k, backend=gl), DepthGrid(k)
        got.append(np.stack([grid(renderer(rec["xy"][t, 0], rec["yaw"][t, 0])) for t in (0, 30, 60)]))
        renderer.close()
    assert (got[0] > 0).sum() > 5
    assert np.abs(got[0] - got[1]).max() * features.DEPTH_RANGE <= 0.01  # the same rays: the same depths


def test_replay_prints_commands_and_writes_figures(small_recording, gl, tmp_path, capsys):
    from xuav_jax.deploy.__main__ import main

    out = tmp_path / "replay.json"
    assert main(["--replay", str(small_recording), "--episodes", "1", "--frames", "12", "--fast",
                 "--resolution", "320x180", "--gl", gl, "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    steps = [line for line in lines if line.startswith("step ")]
    assert len(steps) == 12 and "Velocity Action" in steps[-1] and "steps 7-11" in steps[-1]
    result = json.loads(out.read_text())
    assert result["frames"] == 12 and result["command"].startswith("python -m xuav_jax.deploy --replay")
    assert 0 < result["latency_ms"]["median"] <= result["latency_ms"]["p99"]
    assert result["action_gap_vs_recording"]["median"] < 0.1  # a coarse image: near, not equal


def test_one_image_on_the_command_line(tmp_path, capsys):
    from xuav_jax.deploy.__main__ import main

    image = np.full((36, 64), np.inf, np.float32)
    image[10:26, 28:36] = 4.0  # an obstacle dead ahead
    np.save(tmp_path / "d.npy", image)
    assert main(["--image", str(tmp_path / "d.npy"), "--resolution", "64x36", "--goal", "120,0",
                 "--odometry", "0,0,0,4,0"]) == 0
    out = capsys.readouterr().out
    assert "Depth_33 0.800" in out and "Depth_11 0.000" in out and "command:" in out and "Yaw Rate Action" in out
    assert main(["--image", str(tmp_path / "d.npy"), "--resolution", "64x36", "--goal", "120,0",
                 "--odometry", "0,0,0,4,0", "--out", str(tmp_path / "frame.json")]) == 0
    printed = capsys.readouterr().out
    frame = json.loads((tmp_path / "frame.json").read_text())
    assert f"command: {frame['velocity_m_s']:.2f} m/s, {frame['yaw_rate_deg_s']:+.1f} deg/s" in printed
    assert frame["features"]["Depth_33"] == pytest.approx(0.8) and frame["command"].startswith("python -m xuav_jax.deploy --image")
    assert frame["explanation"] == printed.splitlines()[2:-1] and "(wrote " in printed.splitlines()[-1]


def _held_out_scene() -> np.ndarray:
    """A 160 x 90 planar depth image in metres (110 x 70 deg): sky (inf) above, a 45 m background,
    four obstacles of whole millimetres, each many pixels of one depth (a hole or two cannot
    remove a cell's closest depth)."""
    metres = np.full((90, 160), 45.0, np.float32)
    metres[:25] = np.inf
    for (r0, r1, c0, c1), d in {(30, 70, 70, 95): 3.2, (20, 60, 10, 40): 7.5, (40, 80, 120, 150): 12.25,
                                (50, 90, 45, 60): 18.0}.items():
        metres[r0:r1, c0:c1] = d
    return metres


def test_held_out_camera_files_fly_the_same_command_or_are_refused(tmp_path, capsys):
    """What cameras write, as files: float metres, float millimetres, uint16 millimetres (.npy and
    16-bit PNG), each without and with no-data holes (0).  Each flies the float-metre image's command,
    with the flag its refusal names where it is refused; a refusal is one line, exit 2, no command."""
    from PIL import Image

    from xuav_jax.deploy.__main__ import main

    metres = _held_out_scene()
    holes = np.random.default_rng(7).uniform(size=metres.shape) < 0.08
    grid = DepthGrid(Intrinsics.from_fov(160, 90), zeros="no-data")
    np.testing.assert_array_equal(grid(np.where(holes, 0, metres)), grid(metres))  # the holes lose no closest depth
    mm = np.where(np.isfinite(metres), np.round(metres * 1000), 0)
    files = {"m": metres, "m_holes": np.where(holes, 0, metres), "mm": metres * 1000,
             "mm_holes": np.where(holes, 0, metres * 1000), "u16": mm.astype(np.uint16),
             "u16_holes": np.where(holes, 0, mm).astype(np.uint16)}
    for name, image in files.items():
        np.save(tmp_path / f"{name}.npy", image.astype(image.dtype if image.dtype == np.uint16 else np.float32))
    for name in ("u16", "u16_holes"):
        Image.fromarray(files[name]).save(tmp_path / f"{name}.png")
    base = ["--resolution", "160x90", "--goal", "60,-25", "--odometry", "0,0,0.2,3.5,0.1", "--image"]

    def fly(file: str, *flags: str) -> tuple[int, str, str]:
        code = main(base + [str(tmp_path / file), *flags])
        captured = capsys.readouterr()
        lines = [line for line in captured.out.splitlines() if line.startswith("command:")]
        return code, lines[0] if lines else "", captured.err.strip()

    code, want, _ = fly("m.npy")
    assert code == 0 and want.startswith("command: ")
    refused = {"m_holes.npy": ("at exactly 0", "--zeros no-data"), "mm.npy": ("looks like millimetres", "--units mm"),
               "mm_holes.npy": ("looks like millimetres", "--zeros no-data")}
    for file, words in refused.items():
        code, command, err = fly(file)
        assert code == 2 and not command and len(err.splitlines()) == 1 and all(w in err for w in words), (file, err)
    fixed = {"m_holes.npy": ["--zeros", "no-data"], "mm.npy": ["--units", "mm"],
             "mm_holes.npy": ["--units", "mm", "--zeros", "no-data"], "u16.npy": [], "u16_holes.npy": [],
             "u16.png": [], "u16_holes.png": []}
    for file, flags in fixed.items():
        assert fly(file, *flags)[:2] == (0, want), (file, flags)
    code, command, err = fly("u16.npy", "--zeros", "obstacle")
    assert code == 2 and "a 16-bit depth image's 0 means no data" in err


def _png(path, metres: np.ndarray) -> np.ndarray:
    """``metres`` saved as cameras save depth: a 16-bit PNG of millimetres, 0 (no data) where nothing
    was measured or the depth does not fit 16 bits; returns the millimetres written."""
    from PIL import Image

    mm = np.where(np.isfinite(metres) & (metres * 1000 < 65535.5), np.round(metres * 1000), 0).astype(np.uint16)
    Image.fromarray(mm).save(path)
    return mm


def test_a_16_bit_png_reads_as_millimetres_with_no_data_as_nothing_in_range(tmp_path):
    from xuav_jax.deploy import read_depth_image

    rng = np.random.default_rng(4)
    metres = rng.uniform(0.3, 80.0, (90, 160)).astype(np.float32)
    metres[rng.uniform(size=metres.shape) < 0.2] = np.inf  # no return
    mm = _png(tmp_path / "d.png", metres)
    read = read_depth_image(tmp_path / "d.png")
    assert read.dtype == np.uint16 and (read == mm).all() and (mm == 0).sum() > 1000
    grid = DepthGrid(Intrinsics.from_fov(160, 90))
    np.testing.assert_allclose(grid(read), grid(metres), atol=0.0005 / features.DEPTH_RANGE + 1e-6)
    np.save(tmp_path / "mm.npy", mm)  # the same millimetres as a uint16 array
    np.testing.assert_array_equal(grid(read_depth_image(tmp_path / "mm.npy")), grid(read))
    from PIL import Image

    Image.fromarray((mm // 256).astype(np.uint8)).save(tmp_path / "8bit.png")
    for name, message in (("8bit.png", "is a L PNG, not 16-bit grayscale"), ("none.png", "does not exist"),
                          ("d.tiff", "pass a .png (16-bit millimetres, 0 = no data) or a .npy")):
        (tmp_path / "d.tiff").write_bytes(b"x")
        with pytest.raises(DepthImageError, match=None) as e:
            read_depth_image(tmp_path / name)
        assert message in str(e.value) and "\n" not in str(e.value), name


def test_a_rendered_pose_saved_as_a_16_bit_png_flies_as_its_float_image(small_recording, gl, tmp_path, capsys):
    """A MuJoCo depth render of a recorded pose, saved as a RealSense/ZED tool saves it (16-bit
    millimetres, 0 = no data, here beyond 65.5 m and where nothing was drawn): ``deploy --image``
    gives the features and the command of the float image within the millimetre rounding."""
    from xuav_jax.deploy.__main__ import main
    from xuav_jax.deploy.render import DepthRenderer, scene_spec
    from xuav_jax.flight import recording

    rec = recording.read(small_recording)
    t = int(np.argmax((rec["obs"][:, 0, :25] > 0).sum(axis=1)[: int(rec["length"][0])]))  # the most obstacles in view
    xy, yaw = rec["xy"][t, 0], float(rec["yaw"][t, 0])
    renderer = DepthRenderer(scene_spec("suburban"), ZED, backend=gl)
    metres = renderer(xy, yaw)
    renderer.close()
    mm = _png(tmp_path / "depth.png", metres)
    np.save(tmp_path / "depth.npy", metres)
    assert (mm == 0).any() and (DepthGrid(ZED)(metres) > 0).sum() >= 3
    goal, odometry = rec["goal"][0], [xy[0], xy[1], yaw, 4.0, 0.1]
    printed = {}
    for name in ("depth.png", "depth.npy"):
        assert main(["--image", str(tmp_path / name), "--goal", f"{goal[0]:.4f},{goal[1]:.4f}",
                     "--odometry", ",".join(f"{v:.6f}" for v in odometry)]) == 0
        out = capsys.readouterr().out
        feats = dict(p.rsplit(" ", 1) for p in out.splitlines()[0].removeprefix("features: ").split(", "))
        printed[name] = (np.array([float(feats[n]) for n in features.FEATURE_NAMES]), out.splitlines()[1])
    np.testing.assert_allclose(printed["depth.png"][0], printed["depth.npy"][0], atol=1e-3)  # printed to 3 places
    assert printed["depth.png"][1] == printed["depth.npy"][1]  # "command: 7.41 m/s, -0.4 deg/s (positive = right)"
    from xuav_jax.deploy.pilot import Pilot
    from xuav_jax.flight import policy

    fn, _ = policy.load("sac")
    pilot = Pilot(fn, DepthGrid(ZED), method="gradient", window=1)  # the paper's gradient needs no reference
    a_png, a_float = (pilot(img, goal, xy, yaw, 4.0, 0.1) for img in (mm, metres))
    np.testing.assert_allclose(a_png.obs, a_float.obs, atol=0.0005 / features.DEPTH_RANGE + 1e-6)
    np.testing.assert_allclose(a_png.action, a_float.action, atol=1e-3)


def test_negative_coordinates_follow_their_flags():
    from xuav_jax.deploy.__main__ import build_parser, joined_numbers

    argv = joined_numbers(["--image", "d.png", "--goal", "-118,-20", "--odometry", "-1.5,2e-1,-3,0,-0.1"])
    assert argv == ["--image", "d.png", "--goal=-118,-20", "--odometry=-1.5,2e-1,-3,0,-0.1"]
    args = build_parser().parse_args(argv)
    assert args.goal == [-118.0, -20.0] and args.odometry == [-1.5, 0.2, -3.0, 0.0, -0.1]
    assert joined_numbers(["--goal", "--odometry"]) == ["--goal", "--odometry"]  # a flag stays a flag


def test_help():
    from xuav_jax.deploy.__main__ import build_parser

    text = build_parser().format_help()
    assert "--replay" in text and "--check" in text and "--fast" in text and "planar" in text
