"""``python -m xuav_jax.explain.trust``: the trust suite of every attribution method (the
measurements: :mod:`xuav_jax.explain.trust`); prints each configuration's bars and the method
they choose, and writes ``<out-dir>/<tag>.json``, ``.md`` and the deletion / insertion curves."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from xuav_jax import cli
from xuav_jax.cli import OneLineParser
from xuav_jax.config import Config
from xuav_jax.errors import UsageError
from xuav_jax.explain import trust
from xuav_jax.explain.attribution import METHODS
from xuav_jax.explain.trust import BARS, RESULTS, SCENES, load_recordings, markdown, plot_curves, run_suite
from xuav_jax.files import atomic_write_bytes, remove_stale_temps, writable_folder

MAX_WINDOWS_PER_SCENE = 20_000
"""the most windows per scene the suite takes (each window's steps are re-flown)"""


def count(lo: int):
    """argparse type: an integer >= ``lo``."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m xuav_jax.explain.trust", description=trust.__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES, help="scenes whose recordings are used")
    p.add_argument("--recordings", nargs="+", default=None, metavar="NPZ",
                   help="episodes.npz per scene, in --scenes order (default runs/eval/<scene>/episodes.npz)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recordings name)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                   help=f"attribution methods ({', '.join(METHODS)}; default all)")
    p.add_argument("--windows-per-scene", type=cli.integer(1, MAX_WINDOWS_PER_SCENE, "--windows-per-scene"), default=750,
                   help=f"windows with an action taken per scene (1..{MAX_WINDOWS_PER_SCENE:,}: each re-flies its steps)")
    p.add_argument("--steady-windows-per-scene", type=cli.integer(0, MAX_WINDOWS_PER_SCENE, "--steady-windows-per-scene"), default=250,
                   help="steady windows (a held speed or heading, no Fig. 2 class) taken per scene (0: skip)")
    p.add_argument("--min-windows", type=count(1), default=1000, help="refuse to run on fewer windows in all")
    p.add_argument("--random-draws", type=count(1), default=8, help="random orders per explained action")
    p.add_argument("--timing-repeats", type=count(1), default=100, help="windows timed per method")
    p.add_argument("--no-visual", action="store_true", help="skip timing the visual (no scene build)")
    p.add_argument("--ceiling-actions", type=count(0), default=300,
                   help="explained actions for the exhaustive best-triple ceiling (0: skip)")
    p.add_argument("--seed", type=count(0), default=0, help="window sampling, random orders and noise")
    p.add_argument("--out-dir", default=str(RESULTS), help="where the JSON, PNGs and table go")
    p.add_argument("--tag", default="explanation_trust", help="file name stem of the outputs")
    cli.add_config_arguments(p, Config(), own={"env.scene": "--scenes", "env.scene_seed": "the recordings"})
    return p


def main(argv: list[str] | None = None) -> int:
    return cli.main(_run, build_parser(), argv)


def _progress(label: str, r: dict, seconds: float) -> None:
    d = r["deletion"]
    steady = r.get("steady")
    held = (f" steady x{steady['deletion']['mean']['k3_ratio']:.2f}/{steady['deletion']['vacant']['k3_ratio']:.2f}"
            if steady else "")
    print(f"{label:32s} k=3 x{d['mean']['k3_ratio']:.2f}/{d['vacant']['k3_ratio']:.2f} "
          f"beats {100 * d['mean']['k3_beats_random']:.0f}/{100 * d['vacant']['k3_beats_random']:.0f}%{held} "
          f"bars {sum(b['pass'] for b in r['bars'].values())}/{len(BARS)} ({seconds:.0f} s)", flush=True)


def _run(args) -> int:
    env_config = cli.configured(args, Config()).env  # a bad override: before any work
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; valid: {', '.join(METHODS)}")
    out_dir = writable_folder(Path(args.out_dir))  # checked now, made when the results are in
    recs, checkpoint = load_recordings(args.scenes, args.recordings, args.checkpoint, env_config,
                                       notify=lambda message: print(message, file=sys.stderr))
    report = run_suite(recs, checkpoint, args.methods, env_config, windows_per_scene=args.windows_per_scene,
                       steady_windows_per_scene=args.steady_windows_per_scene, min_windows=args.min_windows,
                       random_draws=args.random_draws, timing_repeats=args.timing_repeats, visual=not args.no_visual,
                       ceiling_actions=args.ceiling_actions, seed=args.seed,
                       command=cli.command("xuav_jax.explain.trust", args), progress=_progress)
    stem = out_dir / args.tag
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot write to {out_dir}: {e.strerror}") from None
    remove_stale_temps(stem.with_suffix(".json"), stem.with_suffix(".md"))
    atomic_write_bytes(stem.with_suffix(".json"), (json.dumps(report, indent=1) + "\n").encode())
    atomic_write_bytes(stem.with_suffix(".md"), markdown(report).encode())
    plot_curves(report, "deletion", out_dir / f"{args.tag}_deletion.png")
    plot_curves(report, "insertion", out_dir / f"{args.tag}_insertion.png")
    chosen, code_default = report["chosen_default"], report["code_default"]
    print(f"the numbers choose {chosen} ({sum(b['pass'] for b in report['results'][chosen]['bars'].values())}/{len(BARS)} "
          f"bars); the code's default is {code_default}" + ("" if chosen == code_default else " (they differ)"))
    print(f"wrote {stem}.json, {stem}.md, {stem}_deletion.png, {stem}_insertion.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
