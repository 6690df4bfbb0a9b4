"""The flight report: page payload, glTF export, video, bad input (the browser test is test_report_browser.py)."""

import base64
import json
import os
import re
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _report(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "xuav_jax.report", *args], capture_output=True, text=True, cwd=cwd, env=env)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """One run of the command where there is no recording yet: it re-runs the evaluation (3
    flights), then writes the page and the glTF binary."""
    out = tmp_path_factory.mktemp("report")
    r = _report("--scene", "urban", "--episodes", "3", "--episode", "1", "--method", "gradient", "--out", "r.html",
                "--glb", "scene.glb", cwd=out)
    assert r.returncode == 0, r.stderr
    assert "re-running the evaluation (3 episodes, seed 0)" in r.stderr
    return out


@pytest.fixture(scope="module")
def recording(outputs):
    return outputs / "runs" / "eval" / "urban" / "episodes.npz"


def _manifest_and_blob(html: str):
    manifest = json.loads(re.search(r'<script type="application/json" id="manifest">(.*?)</script>', html, re.S).group(1))
    b64 = re.search(r'<script type="text/plain" id="blob">(.*?)</script>', html, re.S).group(1)
    raw = zlib.decompress(base64.b64decode(b64))
    arrays = {}
    for name, d in manifest["arrays"].items():
        dt = np.dtype("<" + d["dtype"])
        n = int(np.prod(d["shape"]))
        arrays[name] = np.frombuffer(raw, dt, n, d["offset"]).reshape(d["shape"])
    return manifest, arrays


def test_page_is_self_contained_and_holds_the_explanations(recording, outputs):
    from xuav_jax.explain import explain_window
    from xuav_jax.explain.attribution import make_window_gradients
    from xuav_jax.flight.policy import load as load_policy_fn
    from xuav_jax.sim import features

    html = (outputs / "r.html").read_text()
    assert "default-src 'none'" in html  # the page may fetch nothing
    assert not re.search(r'(src|href)\s*=\s*["\']?(https?:)?//', html), "external resource in the page"
    manifest, arrays = _manifest_and_blob(html)
    with np.load(recording) as z:
        rec = {k: z[k] for k in z.files}
    assert len(manifest["episodes"]) == 3 and manifest["open_episode"] == 1
    assert manifest["checkpoint_sha256"] == str(rec["checkpoint_sha256"]) and len(manifest["commit"]) >= 7
    assert sum(manifest["table"]["counts"].values()) == 3
    assert manifest["method"] == "gradient" and manifest["scene"] == "urban"
    lengths = [int(v) for v in rec["length"]]
    assert arrays["obs"].shape == (sum(lengths), 29) and arrays["xy"].shape == (sum(lengths) + 3, 2)
    assert arrays["grad"].shape == (sum(n - 4 for n in lengths), 2, 29)
    # window 3 of episode 1 is what python -m xuav_jax.explain --episode 1 --window 3 says
    policy_fn, _ = load_policy_fn("sac", None)
    k, w = 1, 3
    ep = manifest["episodes"][k]
    obs, act = rec["obs"][:lengths[k], k], rec["action"][:lengths[k], k]
    e = explain_window(make_window_gradients(policy_fn), obs, act, w)
    i = ep["window"] + w
    np.testing.assert_allclose(arrays["grad"][i], e.gradients, rtol=1e-4, atol=1e-6)
    assert [manifest["lines"][j] for j in arrays["line"][i]] == e.lines
    for a, name in enumerate(features.ACTION_NAMES):
        assert [int(c) for c in arrays["chosen"][i, a] if c >= 0] == e.chosen[name]
    np.testing.assert_array_equal(arrays["obs"][ep["step"]:ep["step"] + lengths[k]], obs)
    # every window's classes as explain gives them: the paper's, or Held in a steady window
    from xuav_jax.explain.classes import HELD, window_classes

    shown = [(manifest["velocity_classes"][v], manifest["yaw_classes"][y])
             for v, y in arrays["cls"][ep["window"]:ep["window"] + lengths[k] - 4]]
    want = [tuple(window_classes(act[s:s + 5]).values()) for s in range(lengths[k] - 4)]
    assert shown == want and any(HELD in pair for pair in want)


def test_glb_holds_the_mjcf_obstacles_and_every_flight(recording, outputs):
    import trimesh

    from xuav_jax._quiet import mujoco
    from xuav_jax.report.glb import Z_UP_TO_Y_UP
    from xuav_jax.scenes.loading import load_model as load_scene_model
    from xuav_jax.sim import depth

    scene = trimesh.load(outputs / "scene.glb", file_type="glb")
    model = load_scene_model("urban")
    arrays = depth.obstacle_arrays(model)
    names = {}
    for kind, a in arrays.items():
        for i, gid in enumerate(a["geom_id"]):
            names[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(gid))] = (kind, a["pos"][i], a["extent"][i], a["size"][i])
    meshes = {k: g for k, g in scene.geometry.items() if not k.startswith(("flight_", "ground"))}
    assert set(meshes) == set(names) and len(meshes) == sum(len(a["pos"]) for a in arrays.values()) == 60
    for name, (kind, pos, ext, size) in names.items():
        tol = 1e-4 if kind == "box" else 0.03 * size[0] + 1e-4  # polygonal capsules and spheres
        np.testing.assert_allclose(meshes[name].bounds, [pos - ext, pos + ext], atol=tol, err_msg=name)
    with np.load(recording) as z:
        lengths, xy = z["length"], z["xy"]
    flights = sorted(k for k in scene.geometry if k.startswith("flight_") and not k.endswith("_tube"))
    assert len(flights) == 3 and "flight_001_tube" in scene.geometry
    for k, name in enumerate(flights):
        v = scene.geometry[name].vertices
        assert np.allclose(v[:, 2], 20.0)
        # (trimesh merges path vertices closer than about a millimetre: the turn in place at the start)
        np.testing.assert_allclose(v[:, :2].min(0), xy[:lengths[k] + 1, k].min(0), atol=1e-2)
        np.testing.assert_allclose(v[:, :2].max(0), xy[:lengths[k] + 1, k].max(0), atol=1e-2)
    # every node stands the z-up world upright in glTF's y-up frame
    for node in scene.graph.nodes_geometry:
        np.testing.assert_allclose(scene.graph[node][0], Z_UP_TO_Y_UP, atol=1e-9)
    assert scene.bounds[1][1] == pytest.approx(max(p[2] + e[2] for _, p, e, _ in names.values()), abs=1e-3)


@pytest.mark.slow
def test_video_of_a_few_steps(recording, tmp_path):
    import imageio_ffmpeg

    from xuav_jax.report.video import RendererError, pick_backend

    try:
        pick_backend(["egl", "osmesa"])
    except RendererError as e:
        pytest.skip(str(e))
    out = tmp_path / "v.mp4"
    r = _report("--scene", "urban", "--recording", str(recording), "--no-html", "--video", str(out), "--video-steps", "12",
                "--video-size", "320x180", "--quiet")
    assert r.returncode == 0, r.stderr
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 12
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def _main(capsys, *args):
    """The command in this process (the subprocess runs above check the same entry point end to end)."""
    from xuav_jax.report.__main__ import main

    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as e:  # argparse
        code = e.code
    return code, capsys.readouterr().err


def test_recording_of_other_weights_is_refused(recording, tmp_path, capsys):
    with np.load(recording) as z:
        rec = {k: z[k] for k in z.files}
    rec["checkpoint_sha256"] = np.array("0" * 64)
    stale = tmp_path / "episodes.npz"
    np.savez_compressed(stale, **rec)
    code, err = _main(capsys, "--scene", "urban", "--recording", str(stale), "--out", str(tmp_path / "r.html"))
    assert code == 2 and "was not flown by the weights" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()


def test_no_renderer_names_every_backend_tried(monkeypatch, capsys, tmp_path):
    from xuav_jax.report import video

    monkeypatch.setattr(video, "probe", lambda b, timeout=60.0: f"{b} library not found")
    code, err = _main(capsys, "--scene", "urban", "--no-html", "--video", str(tmp_path / "v.mp4"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "tried egl (egl library not found); osmesa (osmesa library not found)" in err


def test_atomic_write_leaves_the_old_file_when_interrupted(tmp_path, monkeypatch):
    import os

    from xuav_jax.files import atomic_write_bytes

    target = tmp_path / "report.html"
    atomic_write_bytes(target, b"old")

    def killed(*_, **__):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["report.html"]


def test_current_window_is_the_one_starting_at_the_step():
    from xuav_jax.report.data import current_window

    assert [current_window(8, s) for s in range(8)] == [0, 1, 2, 3, 3, 3, 3, 3]
    assert current_window(4, 0) == -1
