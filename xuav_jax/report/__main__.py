"""``python -m xuav_jax.report --scene urban``: one HTML page for an evaluation, a glTF scene, a flight video.

Reads the evaluation recording ``runs/eval/<scene>/episodes.npz`` as ``python -m
xuav_jax.explain`` does (re-running the evaluation when there is none or it was flown by other
weights; an explicit ``--recording`` of other weights is refused) and writes
``runs/report/<scene>/report.html`` (or ``--out``): one self-contained file, no network
request, with the top view of every flight by outcome (Fig. 4; click one to open it), and for
the open flight a timeline with a scrubber, and at each step the depth grid (the env's, 5x5 by default), the
re-rendered depth image with the flood-filled obstacles (IV-B), both actions, the window's
classes, text and per-feature contributions (Fig. 5), the Table I row and the provenance.

``--glb PATH`` also writes the scene's obstacles and every flight as one glTF binary;
``--video [PATH]`` renders flight ``--episode`` from a chase camera with its explanation on
every frame to MP4 (MuJoCo offscreen: EGL, else OSMesa).  ``--no-html`` skips the page.
A re-run evaluation flies the env of ``--set env.PATH=VALUE`` and ``--env.PATH V``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.cli import OneLineParser
from xuav_jax.errors import UsageError
from xuav_jax.files import portable, remove_stale_temps, writable_file
from xuav_jax.scenes.layout import SCENE_KINDS

OWN = {"env.scene": "--scene", "env.scene_seed": "the recording"}
"""the env fields this command's own options (or its recording) set"""


def build_parser() -> argparse.ArgumentParser:
    from xuav_jax.config import Config

    p = OneLineParser(prog="python -m xuav_jax.report", description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("--scene", default="suburban", choices=SCENE_KINDS, help="which evaluation recording")
    p.add_argument("--episode", type=cli.integer(0, None, "--episode"), default=0,
                   help="the flight the page opens on, and the one --video renders")
    from xuav_jax.explain import attribution  # here: the registry imports JAX, about 1 s of a bare --help

    cli.add_attribution_arguments(p, attribution)
    p.add_argument("--window-size", type=cli.window_size, default=5,
                   help="steps per window (paper: 5 = 0.5 s at 10 Hz)")
    p.add_argument("--recording", default=None, help="episodes.npz to read (default runs/eval/<scene>/episodes.npz)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recording names)")
    p.add_argument("--episodes", type=cli.episodes, default=100,
                   help="episodes of the evaluation to re-run when there is no recording")
    p.add_argument("--seed", type=cli.seed, default=0, help="seed of the evaluation to re-run when there is no recording")
    p.add_argument("--out", default=None, help="the HTML file (default runs/report/<scene>/report.html)")
    p.add_argument("--no-html", action="store_true", help="write only --glb / --video")
    p.add_argument("--glb", default=None, metavar="PATH", help="also write the obstacles and flights as a glTF binary")
    p.add_argument("--video", nargs="?", const="", default=None, metavar="PATH",
                   help="also render flight --episode to MP4 (default runs/report/<scene>/episode<k>.mp4)")
    p.add_argument("--video-size", type=cli.width_height("--video-size", 16, 4096, even=True), default=(640, 360), metavar="WxH", help="video frame size (default 640x360)")
    p.add_argument("--video-steps", type=cli.integer(1, None, "--video-steps"), default=None, metavar="N",
                   help="render only the first N steps of the flight")
    p.add_argument("--gl", default="egl,osmesa", help="offscreen OpenGL backends to try for --video, in order")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    cli.add_config_arguments(p, Config(), own=OWN)
    return p


def _writable(path: Path) -> Path:
    """``path`` if it can be written (its folder made if missing); else a UsageError naming it.
    Creates nothing: :func:`_make` makes the folder once every input has been checked."""
    return writable_file(path)


def _make(path: Path) -> Path:
    """``path``'s folder, made now that the inputs are checked, without what a killed write left there."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot write {path}: {e.strerror}") from None
    remove_stale_temps(path)
    return path


def _load(args, env_config):
    """``(rec, recording path, checkpoint)``: the recording of every flight (:func:`xuav_jax.explain.sources.recording_for`)."""
    from xuav_jax.explain.sources import recording_for

    return recording_for(env_config, args.recording, args.checkpoint, args.episodes, args.seed,
                         notify=lambda message: print(message, file=sys.stderr), episode=args.episode)


def _policy(checkpoint: str, contract):
    from xuav_jax.flight import policy

    return policy.load("sac", checkpoint, contract)


def provenance(rec: dict, rec_path: Path, checkpoint: str, method: str, open_episode: int, command: str = "") -> dict:
    """The page's header: scene, seeds, policy digest and commits, the command."""
    import json

    from xuav_jax.report.data import git_commit

    scene = str(rec.get("scene", "?"))
    seed = int(rec.get("scene_seed", -1))
    card = Path(checkpoint).with_suffix(".json")
    try:
        policy_commit = str(json.loads(card.read_text()).get("git_commit", "unknown"))
    except (OSError, ValueError):
        policy_commit = "unknown"
    return {
        "scene": scene, "scene_seed": seed,
        "scene_label": scene if seed < 0 else f"{scene} (seed {seed})",
        "scene_seed_text": "the committed layout (seed 0)" if seed < 0 else str(seed),
        "seed": int(rec.get("seed", 0)),
        "checkpoint_name": portable(checkpoint),
        "checkpoint_sha256": str(rec.get("checkpoint_sha256", "")),
        "policy_commit": policy_commit,
        "commit": git_commit(),
        "method": method,
        "recording": portable(rec_path),
        "open_episode": open_episode,
        "command": command,
    }


def main(argv: list[str] | None = None) -> int:
    return cli.main(_run, build_parser(), argv)


def _run(args) -> int:
    from xuav_jax.config import Config
    from xuav_jax.files import atomic_write_bytes
    from xuav_jax.sim.env import EnvConfig

    env_config = cli.configured(args, Config(env=EnvConfig(scene=args.scene))).env  # a bad override: before any work
    layout = env_config.camera.layout
    if args.no_html and args.glb is None and args.video is None:
        raise UsageError("--no-html leaves nothing to write: add --glb PATH or --video")
    base = Path("runs") / "report" / args.scene
    html_path = None if args.no_html else _writable(Path(args.out) if args.out else base / "report.html")
    glb_path = None if args.glb is None else _writable(Path(args.glb))
    video_path = None
    backend = None
    if args.video is not None:
        video_path = _writable(Path(args.video) if args.video else base / f"episode{args.episode}.mp4")
        from xuav_jax.report.video import RendererError, pick_backend

        try:
            backend = pick_backend([b.strip() for b in args.gl.split(",") if b.strip()])
        except RendererError as e:
            raise UsageError(str(e)) from None

    rec, rec_path, checkpoint = _load(args, env_config)  # --episode checked there, before any flight
    n_eps = rec["obs"].shape[1]
    k = args.episode
    policy_fn, _ = _policy(checkpoint, env_config.contract)

    from xuav_jax.explain.attribution import get_method
    from xuav_jax.explain.sources import parse_reference
    from xuav_jax.report.data import explain_episodes
    from xuav_jax.scenes.loading import load_model

    scene, seed = str(rec.get("scene", args.scene)), int(rec.get("scene_seed", -1))
    model = load_model(scene, None if seed < 0 else seed)
    reference = parse_reference(args.reference, rec, layout) if get_method(args.method).uses_reference else None
    meta = provenance(rec, rec_path, checkpoint, args.method, k, cli.command("xuav_jax.report", args))
    t0 = time.perf_counter()
    explained = explain_episodes(policy_fn, rec, range(n_eps) if html_path else [k], args.method, args.window_size,
                                 reference, layout)
    t_explain = time.perf_counter() - t0

    if html_path:
        from xuav_jax.report.data import payload
        from xuav_jax.report.html import page

        manifest, blob = payload(rec, explained, model, meta, args.window_size, env_config.camera)
        data = page(manifest, blob, f"Flight report: {meta['scene_label']}")
        atomic_write_bytes(_make(html_path), data)
        print(f"wrote {html_path} ({len(data) / 1e6:.1f} MB, {n_eps} flights, {sum(map(len, explained.values()))} "
              f"windows explained in {t_explain:.1f} s); open it in a browser")
    if glb_path:
        from xuav_jax.report.glb import scene_glb

        data = scene_glb(model, rec, highlight=k)
        atomic_write_bytes(_make(glb_path), data)
        print(f"wrote {glb_path} ({len(data) / 1e6:.1f} MB glTF binary: obstacles and {n_eps} flights)")
    if video_path:
        from xuav_jax.report.video import render_episode

        steps = int(rec["length"][k]) if args.video_steps is None else min(args.video_steps, int(rec["length"][k]))
        stats = render_episode(model, rec, k, explained[k], _make(video_path), backend, size=args.video_size,
                               steps=steps, window_size=args.window_size, label=meta["scene_label"], quiet=args.quiet)
        print(f"wrote {video_path} ({stats['frames']} frames at {args.video_size[0]}x{args.video_size[1]} in "
              f"{stats['seconds']:.1f} s with {backend})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
