"""Choose a training recipe on validation layouts: every candidate policy flies the same episodes.

``python -m experiments.recipe_validation --candidates NAME=runs/a/policy.msgpack,NAME=... [--episodes 1000]``

Each scene kind flies ``--episodes`` episodes spread over its validation layouts (tiled, each
episode in a random one; the paper's centre start, the deterministic policy): suburban and
urban layouts ``--layouts`` (default 4-8). No Table I row is among them (the tables report the
committed scenes and layouts 1-3; training uses the committed suburban scene and layouts 1000+),
so a recipe chosen here is chosen before any table number is seen.  Every candidate flies the
same reset keys (same goals and starts), so two candidates differ only by their policies.

How many episodes tell one point apart: near 98% success a rate over n episodes has a standard
error of sqrt(0.98 * 0.02 / n); with 1,000 episodes per scene (2,000 per candidate) the
difference of two candidates' overall rates has a standard error of about 0.44 points
(sqrt(2 * 0.0196 / 2000)), so a one-point difference is 2.3 standard errors.  Prints and writes
(``--out``, default ``experiments/results/recipe_validation.json``) each candidate's success,
crashes and time limits per scene.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import jax
import numpy as np

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, portable, portable_command
from xuav_jax.sac.checkpoint import load_policy_params
from xuav_jax.sac.selection import episode_keys, success_rates
from xuav_jax.scenes.splits import TRAINING_LAYOUT_SEED, UNSEEN_LAYOUTS
from xuav_jax.sim.env import EnvConfig, make_env
from xuav_jax.sim.features import NUM_ACTIONS

RESULTS = Path(__file__).resolve().parent / "results"
KEY_SALT = 0x7A11  # reset keys of these flights, apart from training's evaluations and the tables'


def _candidates(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, text.split(",")):
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UsageError(f"--candidates takes NAME=PATH items, got {item!r}")
        if not Path(path).is_file():
            raise UsageError(f"--candidates {name}: no such policy file {path}")
        out[name] = path
    if not out:
        raise UsageError("--candidates names no policy")
    return out


def _layouts(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s]
    except ValueError:
        raise UsageError(f"--layouts takes comma-separated integers, got {text!r}") from None
    bad = [s for s in seeds if s in UNSEEN_LAYOUTS or s == 0 or s >= TRAINING_LAYOUT_SEED or s < 0]
    if bad or not seeds:
        raise UsageError(f"--layouts must be validation layouts (not 0, {', '.join(map(str, UNSEEN_LAYOUTS))} "
                             f"or >= {TRAINING_LAYOUT_SEED}), got {text!r}")
    return seeds


def validate(candidates: dict[str, str], layouts: list[int], episodes: int) -> dict:
    """Per scene kind and candidate: success rate and outcome counts over ``episodes`` episodes."""
    keys = episode_keys([0], KEY_SALT, episodes)
    rows = {}
    for scene in ("suburban", "urban"):
        env = make_env(EnvConfig(scene=scene), seeds=layouts).fixed_start()
        for name, path in candidates.items():
            params, _ = load_policy_params(path, env.observation_size, NUM_ACTIONS)
            stacked = jax.tree.map(lambda x: np.asarray(x)[None], params)
            (r,) = success_rates(env, stacked, episodes, keys)
            rows.setdefault(name, {})[scene] = {"success_rate": r["success_rate"], "counts": r["counts"]}
            print(f"{scene:8s} {name}: {100 * r['success_rate']:.1f}% {r['counts']}", flush=True)
    for name, per in rows.items():
        per["overall"] = sum(p["success_rate"] for p in per.values()) / 2
    return rows


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.recipe_validation", description=__doc__.split("\n\n")[0])
    p.add_argument("--candidates", required=True, help="NAME=PATH,... policy files (policy.msgpack)")
    p.add_argument("--layouts", default="4,5,6,7,8", help="validation layout seeds of both scene kinds (default 4-8)")
    p.add_argument("--episodes", type=cli.positive, default=1000, help="episodes per scene kind (default 1000)")
    p.add_argument("--out", default=str(RESULTS / "recipe_validation.json"), help="result JSON")

    def run(args) -> int:
        candidates, layouts = _candidates(args.candidates), _layouts(args.layouts)
        rows = validate(candidates, layouts, args.episodes)
        se = math.sqrt(2 * 0.98 * 0.02 / (2 * args.episodes))
        for name, per in rows.items():
            print(f"{name}: overall {100 * per['overall']:.2f}% (a difference's standard error near 98%: {100 * se:.2f} points)")
        atomic_write_bytes(args.out, (json.dumps({
            "command": portable_command("experiments.recipe_validation", sys.argv[1:] if argv is None else argv),
            "layouts": layouts, "episodes_per_scene": args.episodes, "key_salt": KEY_SALT,
            "difference_standard_error": se,
            "candidates": {n: {"policy": portable(Path(c)), **rows[n]} for n, c in candidates.items()},
        }, indent=2) + "\n").encode())
        return 0

    return cli.main(run, p, argv)


if __name__ == "__main__":
    sys.exit(main())
