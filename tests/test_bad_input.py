"""Every command line, every bad input a user can make: one line on stderr, exit status 2,
nothing written before is damaged, and nothing is created: every row runs in a fresh, empty
working folder, which must stay empty, and no ``--out``/``--glb``/``--video``/``--run-dir``
target it names may appear.  One table per command; the commands run in process."""

import hashlib
import importlib
import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from xuav_jax.sim import features


def _digest(folder: Path) -> dict:
    """Every file's SHA-256 and every folder under ``folder`` (what a bad call must leave alone)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "folder"
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def files(tmp_path_factory, small_recording):
    """A good recording and the bad ones explain, report and the experiments must refuse."""
    d = tmp_path_factory.mktemp("inputs")
    good = d / "good.npz"
    good.write_bytes(small_recording.read_bytes())
    (d / "empty.npz").write_bytes(b"")
    (d / "random.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    (d / "truncated.npz").write_bytes(good.read_bytes()[:2000])
    with np.load(good) as z:
        rec = {k: z[k] for k in z.files}
    np.savez(d / "ten_features.npz", **{**rec, "obs": rec["obs"][..., :10]})
    np.savez(d / "no_obs.npz", **{k: v for k, v in rec.items() if k != "obs"})
    with zipfile.ZipFile(d / "pickled.npz", "w") as z:  # an object array: numpy would offer to unpickle it
        import io

        buf = io.BytesIO()
        np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        z.writestr("obs.npy", buf.getvalue())
    steps = rec["obs"].shape[0]
    for name, values in {
        "nan_obs": {"obs": _poke(rec["obs"], (0, 0, 0), np.nan)},
        "inf_action": {"action": _poke(rec["action"], (1, 2, 0), np.inf)},
        "nan_xy": {"xy": _poke(rec["xy"], (0, 1, 1), np.nan)},
        "outcome_9": {"outcome": _poke(rec["outcome"], (1,), 9)},
        "outcome_negative": {"outcome": _poke(rec["outcome"], (0,), -1)},
        "float_lengths": {"length": rec["length"].astype(np.float32)},
        "scene_mars": {"scene": np.array("mars")},
        "scene_seed_2_40": {"scene_seed": np.array(2**40)},
        "depth_1e30": {"obs": _poke(rec["obs"], (1, 2, 3), 1e30)},
        "action_50": {"action": _poke(rec["action"], (2, 1, 0), 50.0)},
    }.items():
        np.savez(d / f"{name}.npz", **{**rec, **values})
    if rec["length"].min() < steps:  # a NaN past a flight's last step is padding nobody reads: still a recording
        np.savez(d / "nan_padding.npz", **{**rec, "obs": _poke(rec["obs"], (steps - 1, int(np.argmin(rec["length"])), 0), np.nan)})
    from xuav_jax.flight.recording import PER_EPISODE, PER_STEP

    np.savez(d / "no_episodes.npz", **{k: (v[:, :0] if k in PER_STEP else v[:0] if k in PER_EPISODE else v) for k, v in rec.items()})
    _runs(d)
    (d / "a_file").write_text("not a folder\n")
    (d / "not_a_policy.msgpack").write_bytes(b"\x00garbage")
    (d / "scene_without_obstacles.xml").write_text("<mujoco><worldbody><light/></worldbody></mujoco>")
    (d / "malformed.xml").write_text("<mujoco><worldbody><geom type='box'/></mujoco>")
    for name, image in {"ok": np.full((36, 64), 8.0), "nan": np.full((36, 64), np.nan), "negative": np.full((36, 64), -1.0),
                        "zero": np.zeros((36, 64)), "mm": np.full((36, 64), 8000, np.uint16),
                        "mm_float": np.full((36, 64), 8000.0), "holes": np.where(np.eye(36, 64) > 0, 0.0, 8.0)}.items():
        np.save(d / f"depth_{name}.npy", image)  # 64 x 36 depth images for python -m xuav_jax.deploy --image
    (d / "depth_bomb.png").write_bytes(_png_header(20000, 20000))  # a "bomb": 400 M pixels claimed, none there
    return d


def _png_header(width: int, height: int) -> bytes:
    """A 16-bit grayscale PNG of ``width`` x ``height`` whose pixel data is cut after a few rows:
    what Pillow reads as a decompression bomb from its header (a whole one of zeros is a few hundred kB)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    rows = zlib.compress(bytes(4 * (2 * width + 1)))  # four rows of zeros, each with its filter byte
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", rows) + chunk(b"IEND", b"")


def _poke(a: np.ndarray, at: tuple, value) -> np.ndarray:
    a = a.copy()
    a[at] = value
    return a


def _runs(d: Path) -> None:
    """Run folders ``release ship`` must refuse: each has every file, one of them bad."""
    from flax import serialization

    from xuav_jax.flight.policy import default_policy

    shipped = default_policy()
    result = {"wall_clock_s": 12.5, "env_steps": 480000, "device": "cpu: cpu", "final_success_rate": 0.9,
              "commands": ["python -m xuav_jax.train"]}

    def make(name, result_text=None, policy=None):
        run = d / name
        run.mkdir()
        shutil.copyfile(shipped.with_suffix(".json"), run / "policy.json")
        (run / "policy.msgpack").write_bytes(policy if policy is not None else shipped.read_bytes())
        (run / "result.json").write_text(result_text if result_text is not None else json.dumps(result))

    make("good_run")
    make("run_corrupt_result", result_text='{"wall_clock_s": 12.5, "env_st')
    make("run_result_list", result_text="[1, 2]")
    make("run_no_wall_clock", result_text=json.dumps({k: v for k, v in result.items() if k != "wall_clock_s"}))
    make("run_nan_wall_clock", result_text=json.dumps({**result, "wall_clock_s": float("nan")}))
    make("run_random_policy", policy=np.random.default_rng(1).bytes(5000))
    content = serialization.msgpack_restore(shipped.read_bytes())
    kernel = np.array(content["params"]["actor"]["params"]["hidden_0"]["kernel"])
    kernel[3, 4] = np.nan
    content["params"]["actor"]["params"]["hidden_0"]["kernel"] = kernel
    make("run_nan_weights", policy=serialization.msgpack_serialize(content))
    kernel[3, 4] = 1e6  # finite, but no trained policy comes near (xuav_jax.sac.checkpoint.MAX_WEIGHT)
    make("run_huge_weights", policy=serialization.msgpack_serialize(content))
    make("run_other_policy", result_text=json.dumps({**result, "policy_env_steps": 1000}))


_TARGETS = ("--out", "--glb", "--video", "--run-dir", "--onnx")


def _run(module: str, argv: list[str], capsys, files: Path, tmp_path: Path, monkeypatch) -> str:
    """Run a bad call in a fresh working folder: one line, exit 2, nothing changed, nothing created."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    argv = [str(a).replace("{files}", str(files)) for a in argv]
    targets = [Path(argv[i + 1]) for i, a in enumerate(argv[:-1]) if a in _TARGETS]
    existed = {t: os.path.lexists(t) for t in targets}
    before = _digest(files)
    try:
        code = importlib.import_module(module).main(argv)
    except SystemExit as e:  # a script's parser exits (python -m gives the same status)
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (module, argv, code, err)
    assert len(err) == 1 and err[0].startswith("error: "), (module, argv, err)
    assert "Traceback" not in err[0]
    assert _digest(files) == before, "a bad call changed a file it was given"
    created = sorted(str(p.relative_to(cwd)) for p in cwd.rglob("*"))
    assert not created, f"a bad call created {created} in the working folder"
    assert not [t for t in targets if not existed[t] and os.path.lexists(t)], "a bad call created its output"
    return err[0]


LONG_PATH = "{files}/" + "/".join(["d" * 200] * 25)
"""a path of 5,000 bytes: over PATH_MAX (4096), each name within NAME_MAX"""

EVAL = [
    (["--out", LONG_PATH], "longer than the 4096 (PATH_MAX) a path may have"),
    (["--set", "env.wind.mean_speed=1e30"], "env.wind.mean_speed + speed_spread must be <= 30 m/s"),
    (["--set", "env.wind.gust_intensity=1e30"], "env.wind.gust_intensity must be in [0, 30]"),
    (["--set", "env.wind.gust_time_constant=0.01"], "env.wind.gust_time_constant must be >= the control step (0.1 s"),
    (["--out", "{files}/" + "n" * 300], "longer than the 255 a file system allows"),
    (["--checkpoint", "{files}/run_nan_weights/policy.msgpack"], "has non-finite weights"),
    (["--checkpoint", "{files}/run_huge_weights/policy.msgpack"], "above the 1000 no trained policy reaches"),
    (["--set", "env.layouts=100000"], "layouts must be <= 64"),
    (["--scene", "mars"], "invalid choice"),
    (["--episodes", "0"], "--episodes must be an integer in [1, 20000]"),
    (["--episodes", "1000000"], "--episodes must be an integer in [1, 20000]"),
    (["--seed", "99999999999999999999999"], "a seed must be an integer in [0, 4294967295]"),
    (["--seed", "-1"], "a seed must be an integer"),
    (["--scene-seed", "x"], "--scene-seed must be an integer"),
    (["--checkpoint", "/nonexistent/p.msgpack"], "does not exist"),
    (["--checkpoint", "{files}/not_a_policy.msgpack"], "policy card"),
    (["--devices", "3"], "--devices 3 but only 1 cpu device"),
    (["--set", "env.camera.fov_h_deg=200"], "fov_h_deg must be in (0, 180)"),
    (["--set", "env.camera.rows_per_cell=0"], "cols_per_cell, rows_per_cell and col_groups must be >= 1"),
    (["--set", "train.num_envs=4"], "cannot be set here"),
    (["--set", "env.reward.alpha1=abc"], "env.reward.alpha1 must be a float"),
    (["--set", "env.max_steps=nan"], "env.max_steps must be an int"),
    (["--set", "env.goal_radius=nan"], "env.goal_radius must be a finite number"),
    (["--env.reward.alpha1", "abc"], "env.reward.alpha1 must be a float"),
    (["--alpha1", "abc"], "env.reward.alpha1 must be a float"),
    (["--env.camera.fov_h_deg", "200"], "fov_h_deg must be in (0, 180)"),
    (["--env.reward.alpha9", "1"], "unrecognized arguments: --env.reward.alpha9"),
    (["--env.scene", "urban"], "unrecognized arguments: --env.scene"),
    (["--set", "env.scene=urban"], "env.scene is set by --scene here"),
    (["--out", "/proc/nope/x"], "cannot write to /proc/nope/x"),
    (["--out", "/proc"], "cannot write to /proc: /proc is not writable"),  # exists, unwritable (even for root)
    (["--out", "{files}/a_file/eval"], "a_file is not a folder"),
    (["--out", "{files}/a_file"], "a_file is not a folder"),
    (["--seed", "4294967296"], "a seed must be an integer in [0, 4294967295]"),
    (["--scene-seed", "4294967296"], "--scene-seed must be an integer in [0, 4294967295]"),
    (["--episodes", "20001"], "--episodes must be an integer in [1, 20000]"),
    (["--set", "env.camera.grid_rows=0"], "env.camera.grid_rows and grid_cols must be whole numbers >= 1"),
    (["--env.camera.grid_cols", "-2"], "(the depth grid's rows and columns), got 5 x -2"),
    (["--set", "env.camera.grid_rows=5000"], "a 5000 x 5 depth grid has more cells than the camera has pixels"),
    (["--set", "env.camera.grid_rows=500"], "is larger than its sensor (1242 x 2208)"),
    (["--set", "env.camera.grid_cols=7", "env.camera.method=rays"], "col_groups (5) must divide the ray columns"),
    (["--set", "env.camera.grid_rows=7", "env.camera.grid_cols=7"],
     "was trained on a 5x5 depth grid but the environment has 7x7: pass --set env.camera.grid_rows=5"),
    (["--env.camera.depth_range", "30"], "was trained with env.camera.depth_range 20.0 but the environment has 30.0"),
    (["--set", "env.goal_distance=100"], "pass --set env.goal_distance=120.0"),
]

EXPLAIN = [
    (["--recording", "{files}/scene_mars.npz"], "scene_mars.npz is of scene 'mars', not one of suburban, urban"),
    (["--recording", "{files}/scene_seed_2_40.npz"], "has scene_seed 1099511627776, not -1 (the committed scene) or a layout"),
    (["--recording", "{files}/depth_1e30.npz"], "has obs Depth_14 1e+30 at episode 2, step 1, outside the [0, 1] it can take"),
    (["--recording", "{files}/action_50.npz"], "has action Velocity 50 at episode 1, step 2, outside the [-1, 1] it can take"),
    (["--recording", LONG_PATH + "/episodes.npz"], "longer than the 4096 (PATH_MAX) a path may have"),
    (["--episode", "5", "--episodes", "3"], "episode 5 is not in the 3 episodes the evaluation would fly (no recording at"),
    (["--recording", "{files}/no_episodes.npz"], "holds no episodes"),
    (["--recording", "{files}/good.npz", "--checkpoint", "{files}/run_nan_weights/policy.msgpack"], "was not flown by the weights"),
    (["--recording", "{files}/good.npz", "--episode", "9"], "episodes 0..3"),
    (["--recording", "{files}/good.npz", "--window", "100000"], "valid --window is 0.."),
    (["--recording", "{files}/good.npz", "--window-size", "1"], "--window-size must be an integer in [2, 10000]"),
    (["--recording", "{files}/good.npz", "--window-size", "10001"], "--window-size must be an integer in [2, 10000]"),
    (["--recording", "{files}/good.npz", "--method", "lime"], "invalid choice"),
    (["--recording", "{files}/good.npz", "--reference", "1,2,3"], "29"),
    (["--recording", "{files}/good.npz", "--method", "shapley", "--reference", "median"], "--reference must be mean or vacant"),
    (["--recording", "{files}/good.npz", "--checkpoint", "/nonexistent/p.msgpack"], "does not exist"),
    (["--recording", "{files}/missing.npz"], "does not exist"),
    (["--recording", "{files}/empty.npz"], "not a readable episodes.npz (empty)"),
    (["--recording", "{files}/random.npz"], "not a readable episodes.npz"),
    (["--recording", "{files}/truncated.npz"], "not a readable episodes.npz"),
    (["--recording", "{files}/pickled.npz"], "not a readable episodes.npz"),
    (["--recording", "{files}/no_obs.npz"], "has no obs"),
    (["--recording", "{files}/ten_features.npz"], "10-feature observations"),
    (["--recording", "{files}/good.npz", "--out", "/proc/nope/x"], "cannot write to /proc/nope/x"),
    (["--recording", "{files}/good.npz", "--out", "/proc"], "cannot write to /proc: /proc is not writable"),
    (["--recording", "{files}/good.npz", "--out", "{files}/a_file/x"], "a_file is not a folder"),
    (["--recording", "{files}/good.npz", "--episode", "1", "--out", "/proc/x"], "cannot write to /proc/x"),
    (["--recording", "{files}/good.npz", "--episode", "1", "--out", "{files}/a_file/all"], "a_file is not a folder"),
    (["--recording", "{files}/nan_obs.npz"], "nan_obs.npz has non-finite obs (episode 0, step 0)"),
    (["--recording", "{files}/inf_action.npz"], "inf_action.npz has non-finite action (episode 2, step 1)"),
    (["--recording", "{files}/nan_xy.npz"], "nan_xy.npz has non-finite xy (episode 1, step 0)"),
    (["--recording", "{files}/outcome_9.npz", "--episode", "1"], "outcome_9.npz has outcome 9 for episode 1"),
    (["--recording", "{files}/outcome_negative.npz"], "outcome_negative.npz has outcome -1 for episode 0"),
    (["--recording", "{files}/float_lengths.npz"], "float32 lengths, not integers"),
    (["--recording", "{files}/good.npz", "--set", "env.reward.alpha9=1"], "unknown config field 'env.reward.alpha9'"),
    (["--recording", "{files}/good.npz", "--env.camera.fov_h_deg", "200"], "fov_h_deg must be in (0, 180)"),
    (["--recording", "{files}/good.npz", "--set", "env.scene_seed=2"], "env.scene_seed is set by the recording here"),
    (["--recording", "{files}/good.npz", "--set", "env.camera.grid_rows=3", "env.camera.grid_cols=3"],
     "good.npz is of a 5x5 depth grid but the environment has 3x3"),
    (["--recording", "{files}/good.npz", "--set", "env.camera.grid_rows=0"], "grid_rows and grid_cols must be whole"),
    (["--recording", "{files}/good.npz", "--env.camera.depth_range", "30"], "was trained with env.camera.depth_range 20.0"),
    (["--recording", "{files}/good.npz", "--env.camera.fov_h_deg", "100"], "was trained with env.camera.fov_h_deg 110.0"),
    (["--seed", "4294967296"], "a seed must be an integer in [0, 4294967295]"),
    (["--episodes", "20001"], "--episodes must be an integer in [1, 20000]"),
]

REPORT = [
    (["--episode", "5", "--episodes", "3"], "episode 5 is not in the 3 episodes the evaluation would fly (no recording at"),
    (["--recording", "{files}/action_50.npz"], "has action Velocity 50 at episode 1, step 2"),
    (["--recording", "{files}/no_episodes.npz"], "holds no episodes"),
    (["--recording", "{files}/good.npz", "--out", "{files}/" + "n" * 300 + ".html"], "longer than the 255 a file system allows"),
    (["--recording", "{files}/good.npz", "--out", "/dev/null"], "not a regular file"),
    (["--recording", "{files}/good.npz", "--glb", "/dev/null"], "not a regular file"),
    (["--recording", "{files}/good.npz", "--episode", "9"], "episodes 0..3"),
    (["--recording", "{files}/good.npz", "--method", "lime"], "invalid choice"),
    (["--recording", "{files}/truncated.npz"], "not a readable episodes.npz"),
    (["--recording", "{files}/ten_features.npz"], "10-feature observations"),
    (["--recording", "{files}/good.npz", "--out", "/proc/nope/r.html"], "cannot write /proc/nope/r.html"),
    (["--recording", "{files}/good.npz", "--no-html"], "--no-html leaves nothing to write"),
    (["--recording", "{files}/good.npz", "--video-size", "641x360"], "--video-size must be WIDTHxHEIGHT"),
    (["--recording", "{files}/good.npz", "--window-size", "1"], "--window-size must be an integer in [2, 10000]"),
    (["--recording", "{files}/good.npz", "--window-size", "99999999"], "--window-size must be an integer in [2, 10000]"),
    (["--recording", "{files}/nan_obs.npz"], "nan_obs.npz has non-finite obs (episode 0, step 0)"),
    (["--recording", "{files}/outcome_9.npz"], "outcome_9.npz has outcome 9 for episode 1"),
    (["--recording", "{files}/nan_obs.npz", "--out", "{files}/new/r.html"], "has non-finite obs"),
    (["--recording", "{files}/good.npz", "--set", "env.camera.grid_rows=7", "env.camera.grid_cols=7"],
     "is of a 5x5 depth grid but the environment has 7x7"),
    (["--recording", "{files}/good.npz", "--out", "/proc/r.html"], "cannot write /proc/r.html: /proc is not writable"),
    (["--recording", "{files}/good.npz", "--out", "{files}/a_file/r.html"], "a_file is not a folder"),
    (["--recording", "{files}/good.npz", "--out", "{files}"], "it is a folder"),
    (["--recording", "{files}/good.npz", "--glb", "{files}/a_file/s.glb"], "a_file is not a folder"),
    (["--recording", "{files}/good.npz", "--set", "env.reward.alpha9=1"], "unknown config field 'env.reward.alpha9'"),
    (["--recording", "{files}/good.npz", "--env.max_steps", "0"], "max_steps must be >= 1"),
    (["--seed", "4294967296"], "a seed must be an integer in [0, 4294967295]"),
    (["--episodes", "20001"], "--episodes must be an integer in [1, 20000]"),
    (["--recording", "{files}/good.npz", "--checkpoint", "/nonexistent/p.msgpack"], "does not exist"),
    (["--recording", "{files}/good.npz", "--env.camera.depth_range", "30"], "was trained with env.camera.depth_range 20.0"),
]

SCENES = [
    (["--kind", "forest", "--out", "x.xml"], "invalid choice"),
    (["--kind", "urban", "--seed", "-1", "--out", "x.xml"], "seed must be an integer"),
    (["--kind", "urban", "--seed", "1.5", "--out", "x.xml"], "seed must be an integer"),
    (["--kind", "urban"], "--kind and --out are required"),
    (["--kind", "urban", "--out", "/proc/nope/x.xml"], "cannot write /proc/nope/x.xml"),
    (["--kind", "urban", "--seed", "4294967296", "--out", "x.xml"], "a seed must be an integer in [0, 4294967295]"),
    (["--kind", "urban", "--seed", "99999999999999999999999", "--out", "x.xml"], "a seed must be an integer in [0, 4294967295]"),
    (["--kind", "urban", "--out", "/proc/x.xml"], "cannot write /proc/x.xml: /proc is not writable"),
    (["--kind", "urban", "--out", "{files}/a_file/x.xml"], "a_file is not a folder"),
    (["--kind", "urban", "--out", "{files}"], "it is a folder"),
    (["--check", "{files}/missing.xml"], "no such MJCF file"),
    (["--check", "{files}/malformed.xml"], "malformed MJCF"),
    (["--check", "{files}/scene_without_obstacles.xml"], "has no box, capsule or sphere obstacle"),
    (["--check", "{files}/malformed.xml", "--set", "env.camera.fov_h_deg=200"], "fov_h_deg must be in (0, 180)"),
    (["--check", "{files}/malformed.xml", "--env.goal_table", "x"], "env.goal_table must be an int"),
    (["--check", "{files}/malformed.xml", "--set", "env.reward.alpha1=1"], "cannot be set here"),
    (["--check", "{files}/malformed.xml", "--env.reward.alpha1", "1"], "unrecognized arguments"),
    (["--kind", "urban", "--out", "x.xml", "--env.goal_table", "360"], "read by --check only"),
]

RELEASE = [
    (["export", "--onnx", "/dev/null"], "not a regular file"),
    (["export", "--onnx", "{files}/" + "n" * 300 + ".onnx"], "longer than the 255 a file system allows"),
    (["export", "--onnx", "p.onnx", "--policy", "{files}/run_nan_weights/policy.msgpack"], "has non-finite weights"),
    (["ship", "--run", "{files}/run_huge_weights"], "above the 1000 no trained policy reaches"),
    (["seeds", "--name", "n" * 300], "a folder name has at most 255"),
    (["seeds", "--set", "train.replay_capacity=100"], "train.replay_capacity must be >= sac.batch_size"),
    (["seeds", "--set", "sac.actor_hidden=0"], "hidden widths must be >= 1"),
    (["seeds", "--set", "env.layouts=100000"], "layouts must be <= 64"),
    ([], "the following arguments are required"),
    (["export"], "the following arguments are required: --onnx"),
    (["export", "--onnx", "/proc/nope/p.onnx"], "cannot write /proc/nope/p.onnx"),
    (["export", "--onnx", "/proc/p.onnx"], "cannot write /proc/p.onnx: /proc is not writable"),
    (["export", "--onnx", "{files}/a_file/p.onnx"], "a_file is not a folder"),
    (["export", "--onnx", "{files}"], "it is a folder"),
    (["export", "--onnx", "p.onnx", "--policy", "/nonexistent/p.msgpack"], "policy /nonexistent/p.msgpack does not exist"),
    (["export", "--onnx", "p.onnx", "--policy", "{files}/not_a_policy.msgpack"], "policy card"),
    (["export", "--onnx", "p.onnx", "--policy", "{files}/run_random_policy/policy.msgpack"], "is corrupt or not a msgpack file"),
    (["ship", "--run", "{files}/no_run"], "does not exist: ship a finished run"),
    (["table", "--checkpoint", "/nonexistent/p.msgpack"], "does not exist"),
    (["table", "--episodes", "0"], "--episodes must be an integer"),
    (["ship", "--run", "{files}/run_corrupt_result"], "result.json is not readable JSON (JSONDecodeError)"),
    (["ship", "--run", "{files}/run_result_list"], "result.json is not a training result"),
    (["ship", "--run", "{files}/run_no_wall_clock"], "result.json has no wall_clock_s"),
    (["ship", "--run", "{files}/run_nan_wall_clock"], "result.json has an invalid wall_clock_s"),
    (["ship", "--run", "{files}/run_random_policy"], "is corrupt or not a msgpack file"),
    (["ship", "--run", "{files}/run_nan_weights"], "has non-finite weights"),
    (["ship", "--run", "{files}/run_other_policy"], "the policy is not this run's"),
    (["table", "--out", "/proc"], "cannot write to /proc: /proc is not writable"),
    (["table", "--out", "{files}/a_file/table"], "a_file is not a folder"),
    (["table", "--tag", "../x"], "--tag must be letters"),
    (["table", "--episodes", "20001"], "--episodes must be an integer in [1, 20000]"),
    (["table", "--seed", "4294967296"], "a seed must be an integer in [0, 4294967295]"),
    (["table", "--set", "env.reward.alpha1=abc"], "env.reward.alpha1 must be a float"),
    (["table", "--env.camera.fov_h_deg", "200"], "fov_h_deg must be in (0, 180)"),
    (["table", "--set", "env.scene=urban"], "env.scene is set by the row here"),
    (["table", "--set", "train.num_envs=4"], "cannot be set here"),
    (["ship", "--run", "{files}/good_run", "--env.max_steps", "9"], "unrecognized arguments"),
    (["seeds", "--sac.batch_size", "x"], "sac.batch_size must be an int"),
    (["seeds", "--set", "train.seed=3"], "train.seed is set by --seeds here"),
    (["seeds", "--set", "env.camera.grid_cols=0"], "grid_rows and grid_cols must be whole numbers >= 1"),
    (["table", "--set", "env.camera.grid_rows=7", "env.camera.grid_cols=7"], "was trained on a 5x5 depth grid"),
    (["table", "--env.camera.depth_range", "30"], "was trained with env.camera.depth_range 20.0"),
]

TRUST = [
    (["--windows-per-scene", "100000000"], "--windows-per-scene must be an integer in [1, 20000]"),
    (["--method", "lime"], "unknown method"),
    (["--set", "env.reward.alpha9=1"], "unknown config field 'env.reward.alpha9'"),
    (["--env.max_steps", "0"], "max_steps must be >= 1"),
    (["--set", "env.scene=urban"], "env.scene is set by --scenes here"),
    (["--out-dir", "/proc/trust"], "cannot write to /proc/trust: /proc is not writable"),
    (["--out-dir", "{files}/a_file/trust"], "a_file is not a folder"),
    (["--scenes", "suburban", "--recordings", "{files}/good.npz", "--no-visual", "--min-windows", "100000"],
     "fewer than --min-windows 100000"),
    (["--methods", "lime"], "valid: gradient, gradient_x_input"),
    (["--windows-per-scene", "0"], "--windows-per-scene must be an integer in [1, 20000]"),
]


_IMAGE = ["--resolution", "64x36", "--goal", "120,0", "--odometry", "0,0,0,3,0", "--image"]
DEPLOY = [
    (_IMAGE + ["{files}/depth_bomb.png"], "depth_bomb.png is 20000x20000 pixels; a depth image read is at most 16384 a side"),
    (["--replay", "{files}/scene_mars.npz"], "scene_mars.npz is of scene 'mars'"),
    (["--replay", "{files}/scene_seed_2_40.npz"], "has scene_seed 1099511627776"),
    (["--replay", "{files}/action_50.npz"], "has action Velocity 50 at episode 1, step 2"),
    (["--resolution", "64x36", "--goal", "120,0", "--odometry", "0,0,0,1e308,0", "--image", "{files}/depth_ok.npy"],
     "--odometry: value 4 (1e+308) must be in [0, 16]"),
    (["--resolution", "64x36", "--goal", "1e308,0", "--odometry", "0,0,0,3,0", "--image", "{files}/depth_ok.npy"],
     "--goal: value 1 (1e+308) must be in [-300, 300]"),
    (["--replay", "{files}/good.npz", "--rate", "1e-6"], "--rate must be in [0.5, 1000] Hz"),
    (["--replay", "{files}/no_episodes.npz"], "holds no episodes"),
    (_IMAGE + ["{files}/depth_ok.npy", "--checkpoint", "{files}/run_nan_weights/policy.msgpack"], "has non-finite weights"),
    (_IMAGE + ["{files}/depth_nan.npy"], "2304 NaN pixels"),
    (_IMAGE + ["{files}/depth_negative.npy"], "2304 negative pixels"),
    (_IMAGE + ["{files}/depth_zero.npy"], "the depth image is all zero"),
    (_IMAGE + ["{files}/missing.npy"], "does not exist"),
    (_IMAGE + ["{files}/good.npz"], "pass a .png (16-bit millimetres, 0 = no data) or a .npy"),
    (["--image", "{files}/depth_ok.npy", "--goal", "1,2", "--odometry", "0,0,0,3,0"],
     "the depth image is 64x36 (width x height) but --resolution 1280x720 (its default): pass --resolution 64x36, and --intrinsics"),
    (["--image", "{files}/depth_ok.npy", "--goal", "1,2", "--odometry", "0,0,0,3,0", "--resolution", "640x480"],
     "but --resolution 640x480: pass --resolution 64x36"),
    (_IMAGE + ["{files}/depth_ok.npy", "--intrinsics", "38,38,31.5,17.5"],
     "covers 80.2 x 50.7 deg (horizontal x vertical, about its optical axis) but the policy's camera needs 110 x 70 deg"),
    (_IMAGE + ["{files}/depth_holes.npy"], "pass zeros='no-data' (--zeros no-data)"),
    (_IMAGE + ["{files}/depth_mm_float.npy"], "looks like millimetres: a pixel reads 8000"),
    (_IMAGE + ["{files}/depth_mm.npy", "--units", "m"], "units='m' (--units m) is for float images"),
    (["--replay", "{files}/good.npz", "--zeros", "no-data"], "--units and --zeros describe the file of --image"),
    (["--image", "{files}/depth_ok.npy"], "--image needs --goal"),
    (_IMAGE + ["{files}/depth_ok.npy", "--set", "env.camera.fov_h_deg=100"],
     "was trained with env.camera.fov_h_deg 110.0 but the environment has 100.0"),
    (["--replay", "{files}/good.npz", "--set", "env.camera.depth_range=30"], "was trained with env.camera.depth_range 20.0"),
    (["--replay", "{files}/good.npz", "--env.camera.forward_offset", "0.5"], "was trained with env.camera.forward_offset 0.2"),
    (["--replay", "{files}/good.npz", "--set", "env.scene=urban"], "env.scene is set by the recording"),
    (["--replay", "{files}/good.npz", "--set", "env.camera.grid_rows=3", "env.camera.grid_cols=3"],
     "is of a 5x5 depth grid but the environment has 3x3"),
    (["--replay", "{files}/good.npz", "--episodes", "9"], "episodes 0..3"),
    (["--replay", "{files}/truncated.npz"], "not a readable episodes.npz"),
    (["--replay", "{files}/good.npz", "--out", "/proc/nope/r.json"], "cannot write /proc/nope/r.json"),
    (["--replay", "{files}/good.npz", "--resolution", "1280x"], "--resolution must be WIDTHxHEIGHT"),
    (["--replay", "{files}/good.npz", "--intrinsics", "1,2,3"], "--intrinsics must be 4 comma-separated finite numbers"),
    (["--check", "--scenes", "mars"], "--scenes takes scenes from"),
    (["--replay", "{files}/good.npz", "--window-size", "1"], "--window-size must be an integer in [2, 10000]"),
    (["--replay", "{files}/good.npz", "--window-size", "1000000000"], "--window-size must be an integer in [2, 10000]"),
    (["--check", "--resolution", "64x36", "--set", "env.camera.fov_v_deg=60"], "was trained with env.camera.fov_v_deg 70.0"),
    ([], "one of the arguments --replay --check --image is required"),
]


@pytest.mark.parametrize("argv, message", DEPLOY, ids=[" ".join(a) or "(none)" for a, _ in DEPLOY])
def test_deploy(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.deploy.__main__", argv, capsys, files, tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", EVAL, ids=[" ".join(a) for a, _ in EVAL])
def test_eval(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.eval", argv, capsys, files, tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", EXPLAIN, ids=[" ".join(a) for a, _ in EXPLAIN])
def test_explain(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.explain.__main__", ["--no-plots", *argv], capsys, files, tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", REPORT, ids=[" ".join(a) for a, _ in REPORT])
def test_report(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.report.__main__", argv, capsys, files, tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", SCENES, ids=[" ".join(a) for a, _ in SCENES])
def test_scenes(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.scenes.__main__", argv, capsys, files, tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", TRUST, ids=[" ".join(a) for a, _ in TRUST])
def test_trust(argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run("xuav_jax.explain.trust.__main__", ["--out-dir", str(tmp_path / "cwd" / "results"), *argv], capsys, files,
                           tmp_path, monkeypatch)


@pytest.mark.parametrize("argv, message", RELEASE, ids=[" ".join(a) or "(none)" for a, _ in RELEASE])
def test_release(argv, message, capsys, files, tmp_path, monkeypatch):
    # a row that got through would ship over the package's policy: ship to a scratch one instead
    monkeypatch.setattr("xuav_jax.release.__main__.default_policy", lambda: tmp_path / "shipped" / "suburban_sac.msgpack")
    assert message in _run("xuav_jax.release.__main__", argv, capsys, files, tmp_path, monkeypatch)


def test_a_failed_eval_keeps_the_previous_recording(tmp_path, capsys, files):
    """A killed or failed eval leaves the last recording whole (writes are atomic)."""
    from xuav_jax.flight import recording

    out = tmp_path / "eval"
    out.mkdir()
    (out / "episodes.npz").write_bytes((files / "good.npz").read_bytes())
    before = _digest(out)
    assert importlib.import_module("xuav_jax.eval").main(["--out", str(out), "--checkpoint", str(files / "not_a_policy.msgpack")]) == 2
    assert _digest(out) == before
    assert recording.read(out / "episodes.npz")["obs"].shape[-1] == features.NUM_FEATURES


def test_a_finished_run_ships(tmp_path, files):
    """The run ``release ship`` accepts: its policy and card land whole, mode 0644, and load."""
    from xuav_jax.flight import policy
    from xuav_jax.release.ship import ship

    target = tmp_path / "assets" / "suburban_sac.msgpack"
    (tmp_path / "assets").mkdir()
    (tmp_path / "assets" / ".suburban_sac.msgpack.x1y2.tmp").write_bytes(b"left by a killed ship")
    card = ship(files / "good_run", "test", "abc123", target=target)
    assert card["training_wall_clock_s"] == 12.5 and card["git_commit"] == "abc123"
    assert target.read_bytes() == (files / "good_run" / "policy.msgpack").read_bytes()
    assert sorted(p.name for p in target.parent.iterdir()) == ["suburban_sac.json", "suburban_sac.msgpack"]
    mode = 0o666 & ~_umask()
    assert {p.stat().st_mode & 0o777 for p in target.parent.iterdir()} <= {mode, 0o644}
    policy.load("sac", str(target))


def test_table_writes_its_files_once_the_rows_are_in(tmp_path, monkeypatch, capsys):
    """``release table`` (rows faked): its folder is made after the rows, its files whole and 0644."""
    from xuav_jax.release import table
    from xuav_jax.release.__main__ import main

    card = tmp_path / "shipped" / "suburban_sac.json"
    card.parent.mkdir()
    card.write_text('{"format": "x"}')
    monkeypatch.setattr(table, "default_policy", lambda: card.with_suffix(".msgpack"))
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "results" / "new"

    def rows(checkpoint, episodes, seed, straight, out_dir, quiet, log, env):
        assert not out.exists(), "the output folder was made before the work"
        (out_dir / "suburban_committed").mkdir(parents=True)
        (out_dir / "suburban_committed" / "topview.png").write_bytes(b"png")
        return [{"label": "suburban", "policy": "sac", "counts": dict.fromkeys(("success", "crash", "time_limit",
                 "out_of_bounds"), 1), "success_rate": 0.25}]

    monkeypatch.setattr(table, "table_rows", rows)
    assert main(["table", "--out", str(out), "--episodes", "4"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["table.json", "table.md", "topview_suburban.png"]
    assert json.loads(card.read_text())["success_rates"] == {"table suburban": 0.25}
    assert {p.stat().st_mode & 0o777 for p in [*out.iterdir(), card]} <= {0o666 & ~_umask(), 0o644}


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_recorded_values_past_a_flight_are_not_checked(files):
    """Only the steps a flight has are checked: what follows its end is padding nobody reads."""
    from xuav_jax.flight import recording

    if not (files / "nan_padding.npz").exists():
        pytest.skip("every flight of the small recording runs to the time limit")
    assert np.isnan(recording.read(files / "nan_padding.npz")["obs"]).any()


def test_eval_removes_what_a_killed_write_left(tmp_path, capsys, files):
    """``.episodes.npz.*.tmp`` of a killed eval goes on the next start (before the policy is even loaded)."""
    out = tmp_path / "eval"
    out.mkdir()
    (out / ".episodes.npz.abc123.tmp").write_bytes(b"half a recording")
    (out / ".topview.png.abc123.tmp").write_bytes(b"half a figure")
    (out / "notes.tmp").write_text("not ours")
    assert importlib.import_module("xuav_jax.eval").main(["--out", str(out), "--checkpoint", str(files / "not_a_policy.msgpack")]) == 2
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["notes.tmp"]


EXPERIMENTS = [
    ("experiments.crash_report", ["{files}/truncated.npz"], "not a readable episodes.npz"),
    ("experiments.crash_report", ["{files}/good.npz", "--bogus"], "unrecognized arguments"),
    ("experiments.stall_probe", ["{files}/random.npz"], "not an evaluation recording"),
    ("experiments.straight_baseline", ["--bogus"], "unrecognized arguments"),
    ("experiments.bench_env", ["--envs", "0"], "env counts must be positive integers"),
    ("experiments.select_policy", ["--candidates", "/nonexistent.msgpack"], "no such policy file"),
    ("experiments.bench_report", ["--bogus"], "unrecognized arguments: --bogus (see --help)"),
    ("experiments.bench_report", ["--repeats", "0"], "--repeats must be an integer in [1, 1000]"),
    ("experiments.repro_check", ["--seed", "99999999999999999999999"], "a seed must be an integer in [0, 4294967295]"),
    ("xuav_jax.release.__main__", ["seeds", "--seeds", ""], "--seeds must be distinct integers"),
    ("xuav_jax.release.__main__", ["seeds", "--seeds", "0,0"], "--seeds must be distinct integers"),
    ("xuav_jax.release.__main__", ["seeds", "--seeds", "0-99999999999"], "--seeds must be distinct integers"),
    ("xuav_jax.release.__main__", ["seeds", "--preset", "tpu"], "preset"),
    ("xuav_jax.release.__main__", ["seeds", "--set", "train.total_env_steps=100"], "must exceed train.learning_starts"),
    ("xuav_jax.release.__main__", ["seeds", "--seeds", "0-999", "--runs-dir", "{files}/../seeds_run"], "replay"),
]


@pytest.mark.slow
@pytest.mark.end_to_end  # experiments/ (research) stays out of the fast set
@pytest.mark.parametrize("module, argv, message", EXPERIMENTS, ids=[f"{m} {' '.join(a)}" for m, a, _ in EXPERIMENTS])
def test_experiments(module, argv, message, capsys, files, tmp_path, monkeypatch):
    assert message in _run(module, argv, capsys, files, tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("module, argv", [
    ("xuav_jax.eval", ["--scene", "mars"]),
    ("xuav_jax.explain", ["--episode", "-1"]),
    ("xuav_jax.report", ["--episodes", "0"]),
    ("xuav_jax.scenes", ["--kind", "forest", "--out", "x.xml"]),
    ("xuav_jax.train", ["--total-env-steps", "-1"]),
    ("xuav_jax.release", ["seeds", "--seeds", "3-1"]),
])
def test_the_commands_as_programs(module, argv, tmp_path):
    """The tables above call each command's ``main``; ``python -m`` gives the same one line and exit 2."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: "), r.stderr
    assert not list(tmp_path.iterdir()), "a bad call created a file"


@pytest.mark.slow
def test_an_unusable_jax_backend_is_one_line(tmp_path):
    """``JAX_PLATFORMS`` naming a backend this machine lacks: one line, exit 2, nothing written."""
    import subprocess
    import sys

    env = {**os.environ, "JAX_PLATFORMS": "nosuchbackend"}
    done = subprocess.run([sys.executable, "-m", "xuav_jax.eval", "--episodes", "1", "--out", str(tmp_path / "out")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and "JAX cannot start the backend 'nosuchbackend'" in err[0], done.stderr
    assert list(tmp_path.iterdir()) == []
