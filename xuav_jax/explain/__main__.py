"""``python -m xuav_jax.explain --episode 2 --window 91``: explain a window of a flight.

``--method`` picks the attribution (:data:`xuav_jax.explain.attribution.METHODS`; ``gradient``
is the paper's) and ``--reference`` what the contributions are measured against (``mean``,
``vacant`` or one comma-separated number per feature, 29 for the 5 x 5 grid; the gradient needs none).

Reads the evaluation recording ``runs/eval/<scene>/episodes.npz`` (``python -m xuav_jax.eval``
writes it); if there is none, or it was flown by other weights than the policy that explains
it, it re-runs that evaluation deterministically (same seed, same policy, same flights) and
says so.  Prints the paper's textual explanation of steps
``W .. W + size - 1`` and writes, under ``runs/explain/<scene>/ep<k>_w<W>/``:
``explanation.json`` (attributions, classes, chosen features, text), ``gradients.png`` (Fig. 5a),
``visual.png`` (the flood-filled obstacles in the re-rendered depth image with the text, IV-B)
and ``visual_raw.png`` (the same image alone, the fast path).
``--all`` prints every window of the episode with a distinguishable action, as a timeline.
A window without one says so and names the nearest windows of the episode that have one.
The env a re-run evaluation and the visual fly takes ``--set env.PATH=VALUE`` and ``--env.PATH V``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from xuav_jax import cli
from xuav_jax.cli import OneLineParser, UsageError
from xuav_jax.explain.attribution import DEFAULT_METHOD, DEFAULT_REFERENCE, METHODS, REFERENCES
from xuav_jax.explain.sources import parse_reference
from xuav_jax.files import portable
from xuav_jax.scenes.layout import SCENE_KINDS

OWN = {"env.scene": "--scene", "env.scene_seed": "the recording"}
"""the env fields this command's own options (or its recording) set"""


def build_parser() -> OneLineParser:
    from xuav_jax.config import Config

    p = OneLineParser(prog="python -m xuav_jax.explain", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("--scene", default="suburban", choices=SCENE_KINDS, help="which evaluation recording")
    p.add_argument("--episode", type=cli.integer(0, None, "--episode"), default=0, help="episode index in the recording")
    p.add_argument("--window", type=cli.integer(0, None, "--window"), default=0, help="first step W of the window")
    p.add_argument("--window-size", type=cli.window_size, default=5,
                   help="steps per window (paper: 5 = 0.5 s at 10 Hz)")
    p.add_argument("--method", default=DEFAULT_METHOD, choices=tuple(METHODS),
                   help=f"attribution method (default {DEFAULT_METHOD}; gradient is the paper's)")
    p.add_argument("--reference", default=DEFAULT_REFERENCE,
                   help=f"what contributions are measured against: {' or '.join(REFERENCES)} (of the recording), "
                        f"or one comma-separated value per feature (29 for the 5x5 grid) (default {DEFAULT_REFERENCE})")
    p.add_argument("--all", action="store_true", help="print every window with a distinguishable action (timeline)")
    p.add_argument("--recording", default=None, help="episodes.npz to read (default runs/eval/<scene>/episodes.npz)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recording names)")
    p.add_argument("--episodes", type=cli.episodes, default=100,
                   help="episodes of the evaluation to re-run when there is no recording")
    p.add_argument("--seed", type=cli.seed, default=0,
                   help="seed of the evaluation to re-run when there is no recording")
    p.add_argument("--out", default=None, help="output folder (default runs/explain/<scene>/ep<k>_w<W>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    cli.add_config_arguments(p, Config(), own=OWN)
    return p


def load_recording(args) -> tuple[dict, Path, str]:
    """The recording of ``--recording``/``--scene`` and the policy to explain it with
    (:func:`xuav_jax.eval.recording_for`: the default recording is flown again when it is missing or stale)."""
    from xuav_jax.eval import recording_for

    return recording_for(args.scene, args.recording, args.checkpoint, args.episodes, args.seed, getattr(args, "overrides", []),
                episode=getattr(args, "episode", None))


def main(argv: list[str] | None = None) -> int:
    return cli.main(_run, build_parser(), argv)


def _run(args) -> int:
    from xuav_jax.explain import distinguishable_windows, explain_window, nearest_windows
    from xuav_jax.explain.attribution import get_method, make_attribution
    from xuav_jax.flight import policy
    from xuav_jax.files import atomic_write_bytes
    from xuav_jax.config import Config
    from xuav_jax.sim.env import EnvConfig

    env_config = cli.configured(args, Config(env=EnvConfig(scene=args.scene))).env  # a bad override: before any work
    k = args.episode
    out = Path(args.out) if args.out else Path("runs") / "explain" / args.scene / (
        f"ep{k}_all" if args.all else f"ep{k}_w{args.window}")
    cli.writable_folder(out)  # before the recording is read or re-flown; made when the first file is written
    rec, rec_path, checkpoint = load_recording(args)
    n_eps = rec["obs"].shape[1]
    if k >= n_eps:
        raise UsageError(f"episode {k} is not in {rec_path} (episodes 0..{n_eps - 1})")
    length = int(rec["length"][k])
    ws = args.window_size
    if length < ws:
        raise UsageError(f"episode {k} has only {length} steps, fewer than the window size {ws}")
    last = length - ws
    if not args.all and args.window > last:
        raise UsageError(f"window {args.window}..{args.window + ws - 1} runs past the end of episode {k} "
                         f"({length} steps): valid --window is 0..{last}")
    method = get_method(args.method)
    layout = env_config.camera.layout
    reference = parse_reference(args.reference, rec, layout) if method.uses_reference else None
    policy_fn, _ = policy.load("sac", checkpoint, layout)
    grads_fn = make_attribution(policy_fn, method.name, reference)
    obs, act = rec["obs"][:length, k], rec["action"][:length, k]
    outcome = str(rec["outcome_names"][int(rec["outcome"][k])]) if "outcome_names" in rec else str(int(rec["outcome"][k]))

    if args.all:
        print(f"episode {k} ({length} steps, {outcome}): windows of {ws} steps with a distinguishable action")
        rows = []
        for w in range(0, last + 1):
            e = explain_window(grads_fn, obs, act, w, ws, layout=layout)
            if all(c == "-" for c in e.classes.values()):
                continue
            rows.append(e.to_json())
            print(f"[{w:4d}-{w + ws - 1:4d}]  " + "\n              ".join(e.lines))
        _make(out, "timeline.json")
        atomic_write_bytes(out / "timeline.json",
                           (json.dumps({"episode": k, "window_size": ws, "windows": rows}, indent=2) + "\n").encode())
        print(f"({len(rows)} windows; wrote {out}/timeline.json)")
        return 0

    w = args.window
    e = explain_window(grads_fn, obs, act, w, ws, layout=layout)
    print(f"episode {k}, steps {w} to {w + ws - 1} ({outcome} flight), {method.name} attribution:")
    for line in e.lines:
        print(line)
    nearest = []
    if not e.distinguishable:
        nearest = nearest_windows(distinguishable_windows(act, ws), w)
        where = " and ".join(f"--window {s} (steps {s}-{s + ws - 1})" for s in nearest)
        print(f"no distinguishable action in steps {w}-{w + ws - 1} (the flight is steady there); "
              + (f"nearest windows with one: {where}" if nearest else f"episode {k} has no window with one"))
    _make(out, "explanation.json")
    payload = {"scene": args.scene, "episode": k, "recording": portable(rec_path), "checkpoint": portable(checkpoint),
               "method": method.name, "units": method.units,
               "reference": None if reference is None else dict(zip(layout.names, map(float, reference))),
               **e.to_json(), "nearest_distinguishable_windows": nearest}
    if not args.no_plots:
        from xuav_jax.explain.visual import (
            Renderer,
            VisualConfig,
            plot_gradients,
            plot_visual,
            save_png,
            segments,
            visual_rgb,
        )
        import dataclasses

        from xuav_jax.sim.env import make_env

        seed = int(rec.get("scene_seed", -1))
        env = make_env(dataclasses.replace(env_config, scene_seed=None if seed < 0 else seed))
        cfg = VisualConfig()
        image = Renderer(env, cfg)(rec["xy"][w, k], rec["yaw"][w, k])
        chosen_depth = sorted({i for v in e.chosen.values() for i in v})
        masks = segments(image, chosen_depth, e.values, cfg, layout)
        title = f"{args.scene} episode {k}, steps {w}-{w + ws - 1}: depth image at step {w}"
        cam = env.config.camera
        plot_visual(image, masks, out / "visual.png", title, e.lines, fov_deg=(cam.fov_h_deg, cam.fov_v_deg), layout=layout)
        save_png(visual_rgb(image, masks, layout=layout), out / "visual_raw.png")
        quantity = "d {action} / d feature" if method.name == "gradient" else f"{method.name}: {{action}} (action)"
        plot_gradients(e.gradients, e.chosen, e.classes, out / "gradients.png",
                       f"episode {k}, steps {w}-{w + ws - 1}, {method.name}", quantity, layout)
        payload["highlighted"] = {layout.names[i]: int(m.sum()) for i, m in masks.items()}
    atomic_write_bytes(out / "explanation.json", (json.dumps(payload, indent=2) + "\n").encode())
    print(f"(wrote {out}/)")
    return 0


def _make(out: Path, name: str) -> None:
    """Make ``out`` (checked writable before the work) and remove what a killed write of ``name`` left."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot write to {out}: {err.strerror}") from None
    cli.remove_stale_temps(out / name)


if __name__ == "__main__":
    sys.exit(main())
