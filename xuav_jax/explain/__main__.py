"""``python -m xuav_jax.explain --episode 2 --window 91``: explain a window of a flight.

``--method`` picks the attribution (:data:`xuav_jax.explain.attribution.METHODS`; ``gradient``
is the paper's) and ``--reference`` what the contributions are measured against (``mean``,
``vacant`` or one comma-separated number per feature, 29 for the 5 x 5 grid; the gradient needs none).

Reads the evaluation recording ``runs/eval/<scene>/episodes.npz`` (``python -m xuav_jax.eval``
writes it); if there is none, or it was flown by other weights than the policy that explains
it, it flies that evaluation again deterministically (same seed, same policy, same flights),
writes it there and says so.

With ``--window W``: prints the textual explanation of steps ``W .. W + size - 1`` and writes,
under ``runs/explain/<scene>/ep<k>_w<W>/``: ``explanation.json`` (attributions, classes, chosen
features, text), ``gradients.png`` (Fig. 5a), ``visual.png`` (the flood-filled obstacles and the
chosen vacant cells in the re-rendered depth image with the text, IV-B) and ``visual_raw.png``
(the same image alone, the fast path).  A window the paper explains gets its Fig. 2 classes and
lines; a steady one (no class, speed or heading held) gets ``Held`` and the features that hold
the action where it is (``Velocity Action : Held Due to : ...``; docs/explanations.md).
Without ``--window``: one line per window of the episode (steps, both classes, the features
named), ``*`` marking the windows the paper explains, written to ``runs/explain/<scene>/ep<k>/windows.json``.
The env a flight and the visual fly takes ``--set env.PATH=VALUE`` and ``--env.PATH V``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from xuav_jax import cli
from xuav_jax.cli import OneLineParser
from xuav_jax.config import Config
from xuav_jax.errors import UsageError
from xuav_jax.explain import distinguishable_windows, explain_window, nearest_windows
from xuav_jax.explain import attribution
from xuav_jax.explain.attribution import get_method, make_attribution
from xuav_jax.explain.sources import parse_reference, recording_for
from xuav_jax.explain.visual import (
    Renderer,
    VisualConfig,
    plot_gradients,
    plot_visual,
    save_png,
    segments,
    vacant_cells,
    visual_rgb,
)
from xuav_jax.files import atomic_write_bytes, portable, remove_stale_temps, writable_folder
from xuav_jax.flight import policy
from xuav_jax.scenes.layout import SCENE_KINDS
from xuav_jax.sim.env import EnvConfig, make_env

PNGS = ("gradients.png", "visual.png", "visual_raw.png")
"""the figures of one explained window (what a killed write of them leaves is swept first)"""
OWN = {"env.scene": "--scene", "env.scene_seed": "the recording"}
"""the env fields this command's own options (or its recording) set"""


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m xuav_jax.explain", description=__doc__.split("\n\n")[0].strip("`"))
    p.add_argument("--scene", default="suburban", choices=SCENE_KINDS, help="which evaluation recording")
    p.add_argument("--episode", type=cli.integer(0, None, "--episode"), default=0, help="episode index in the recording")
    p.add_argument("--window", type=cli.integer(0, None, "--window"), default=None,
                   help="first step W of the window (default: every window of the episode, one line each)")
    p.add_argument("--window-size", type=cli.window_size, default=5,
                   help="steps per window (paper: 5 = 0.5 s at 10 Hz)")
    cli.add_attribution_arguments(p, attribution)
    p.add_argument("--recording", default=None, help="episodes.npz to read (default runs/eval/<scene>/episodes.npz)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recording names)")
    p.add_argument("--episodes", type=cli.episodes, default=100,
                   help="episodes of the evaluation to re-run when there is no recording")
    p.add_argument("--seed", type=cli.seed, default=0,
                   help="seed of the evaluation to re-run when there is no recording")
    p.add_argument("--out", default=None,
                   help="output folder (default runs/explain/<scene>/ep<k>_w<W>, or ep<k> without --window)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    cli.add_config_arguments(p, Config(), own=OWN)
    return p


def main(argv: list[str] | None = None) -> int:
    return cli.main(_run, build_parser(), argv)


def _run(args) -> int:
    env_config = cli.configured(args, Config(env=EnvConfig(scene=args.scene))).env  # a bad override: before any work
    k = args.episode
    base = Path("runs") / "explain" / args.scene
    out = Path(args.out) if args.out else base / (f"ep{k}" if args.window is None else f"ep{k}_w{args.window}")
    writable_folder(out)  # before the recording is read or re-flown; made when the first file is written
    method = get_method(args.method)
    layout = env_config.camera.layout
    if method.uses_reference:
        parse_reference(args.reference, None, layout)  # a bad --reference: before a flight
    rec, rec_path, checkpoint = recording_for(env_config, args.recording, args.checkpoint, args.episodes, args.seed,
                                              notify=lambda message: print(message, file=sys.stderr), episode=k)
    index = k
    length = int(rec["length"][index])
    ws = args.window_size
    if length < ws:
        raise UsageError(f"episode {k} has only {length} steps, fewer than the window size {ws}")
    last = length - ws
    if args.window is not None and args.window > last:
        raise UsageError(f"window {args.window}..{args.window + ws - 1} runs past the end of episode {k} "
                         f"({length} steps): valid --window is 0..{last}")
    reference = parse_reference(args.reference, rec, layout) if method.uses_reference else None
    policy_fn, _ = policy.load("sac", checkpoint, env_config.contract)
    attribute = make_attribution(policy_fn, method.name, reference)
    obs, act = rec["obs"][:length, index], rec["action"][:length, index]
    outcome = str(rec["outcome_names"][int(rec["outcome"][index])]) if "outcome_names" in rec else str(int(rec["outcome"][index]))
    source = {"scene": args.scene, "episode": k, "recording": portable(rec_path), "checkpoint": portable(checkpoint), "method": method.name, "units": method.units,
              "reference": None if reference is None else dict(zip(layout.names, map(float, reference)))}
    if args.window is None:
        return _episode(out, source, attribute, obs, act, k, length, outcome, ws, layout, method)
    return _window(out, source, attribute, obs, act, k, outcome, args, layout, method, rec, index, env_config)


def _contributions(method) -> bool:
    """Whether the method's attributions are signed contributions against a reference (every one
    but the gradient): only those name what holds a held action."""
    return method.uses_reference


def _episode(out: Path, source: dict, attribute, obs, act, k: int, length: int, outcome: str, ws: int, layout,
             method) -> int:
    """Every window of the episode, one line each, and ``windows.json``."""
    starts = range(0, length - ws + 1)
    grads = attribute(obs[[range(w, w + ws) for w in starts]]) if len(starts) else []
    windows = [explain_window(lambda _o, g=grads[w]: g, obs, act, w, ws, layout=layout,
                              contributions=_contributions(method)) for w in starts]
    paper = sum(e.distinguishable for e in windows)
    steady = sum(e.steady for e in windows)
    print(f"episode {k} ({length} steps, {outcome} flight), {method.name} attribution: {len(windows)} windows of "
          f"{ws} steps; * the {paper} the paper explains (Fig. 2 classes), {steady} steady (Held), the rest -")
    print(f"  {'steps':>9}  {'velocity':<17} {'yaw rate':<21} features (velocity | yaw rate)")
    for e in windows:
        v, y = (e.classes[name] for name in e.classes)
        named = " | ".join(line.split(" Due to : ", 1)[1] if " Due to : " in line else "-" for line in e.lines)
        print(f"{'*' if e.distinguishable else ' '} {e.start:4d}-{e.start + ws - 1:<4d}  {v:<17} {y:<21} {named}")
    _make(out, "windows.json")
    payload = {**source, "window_size": ws, "length": length, "outcome": outcome,
               "windows": [{**e.to_json(), "steady": e.steady} for e in windows]}
    atomic_write_bytes(out / "windows.json", (json.dumps(payload, indent=2) + "\n").encode())
    print(f"(wrote {out}/windows.json)")
    return 0


def _window(out: Path, source: dict, attribute, obs, act, k: int, outcome: str, args, layout, method, rec: dict,
            index: int, env_config: EnvConfig) -> int:
    """One window: its text, ``explanation.json`` and the plots."""
    w, ws = args.window, args.window_size
    e = explain_window(attribute, obs, act, w, ws, layout=layout, contributions=_contributions(method))
    print(f"episode {k}, steps {w} to {w + ws - 1} ({outcome} flight), {method.name} attribution:")
    for line in e.lines:
        print(line)
    nearest = []
    if not e.distinguishable:
        nearest = nearest_windows(distinguishable_windows(act, ws), w)
        where = " and ".join(f"--window {s} (steps {s}-{s + ws - 1})" for s in nearest)
        what = ("the flight is steady there: what holds it is above" if e.steady
                else "the commands waver there, neither a change nor held")
        print(f"no Fig. 2 class in steps {w}-{w + ws - 1} ({what}); "
              + (f"nearest windows the paper explains: {where}" if nearest else f"the paper explains no window of episode {k}"))
    _make(out, "explanation.json", *PNGS)
    payload = {**source, **e.to_json(), "steady": e.steady, "nearest_distinguishable_windows": nearest}
    if not args.no_plots:
        seed = int(rec.get("scene_seed", -1))
        scene_env = make_env(dataclasses.replace(env_config, scene_seed=None if seed < 0 else seed))
        cfg = VisualConfig()
        image = Renderer(scene_env, cfg)(rec["xy"][w, index], rec["yaw"][w, index])
        chosen_depth = sorted({i for v in e.chosen.values() for i in v})
        masks = segments(image, chosen_depth, e.values, cfg, layout)
        vacant = vacant_cells(chosen_depth, e.values, layout)
        title = f"{args.scene} episode {k}, steps {w}-{w + ws - 1}: depth image at step {w}"
        cam = scene_env.config.camera
        plot_visual(image, masks, out / "visual.png", title, e.lines, fov_deg=(cam.fov_h_deg, cam.fov_v_deg),
                    layout=layout, vacant=vacant)
        save_png(visual_rgb(image, masks, layout=layout, vacant=vacant), out / "visual_raw.png")
        quantity = "d {action} / d feature" if method.name == "gradient" else f"{method.name}: {{action}} (action)"
        plot_gradients(e.gradients, e.chosen, e.classes, out / "gradients.png",
                       f"episode {k}, steps {w}-{w + ws - 1}, {method.name}", quantity, layout)
        payload["highlighted"] = {layout.names[i]: int(m.sum()) for i, m in masks.items()}
        payload["vacant_highlighted"] = [layout.names[i] for i in vacant]
    atomic_write_bytes(out / "explanation.json", (json.dumps(payload, indent=2) + "\n").encode())
    print(f"(wrote {out}/)")
    return 0


def _make(out: Path, *names: str) -> None:
    """Make ``out`` (checked writable before the work) and remove what a killed write of ``names`` left."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot write to {out}: {err.strerror}") from None
    remove_stale_temps(*(out / name for name in names))


if __name__ == "__main__":
    sys.exit(main())
