"""How often does flying straight at the goal crash?  (Scene hardness, issue: >= 40%.)

``python -m experiments.straight_baseline [--episodes 100] [--seed 0]`` runs the scripted
straight controller (:func:`xuav_jax.flight.baselines.straight_policy`) on 100 random-goal episodes
in each committed scene and writes ``experiments/results/straight_baseline.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax

from xuav_jax import cli
from xuav_jax.files import portable_command
from xuav_jax.flight.baselines import straight_policy
from xuav_jax.sim.env import make_env
from xuav_jax.sim.rollout import outcome_counts, run_episodes

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.straight_baseline", description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=100, help="episodes per scene")
    p.add_argument("--seed", type=int, default=0, help="goal/heading seed")
    p.add_argument("--out", default=str(RESULTS / "straight_baseline.json"), help="result JSON path")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    result = {"command": portable_command("experiments.straight_baseline", argv or sys.argv[1:]),
              "device": f"{jax.devices()[0].device_kind} ({platform.processor() or platform.machine()})",
              "episodes": args.episodes, "seed": args.seed, "scenes": {}}
    for scene in ("suburban", "urban"):
        env = make_env(scene)
        t = time.time()
        out = run_episodes(env, straight_policy, args.episodes, seed=args.seed)
        counts = outcome_counts(out["outcome"])
        rate = counts["crash"] / args.episodes
        result["scenes"][scene] = {**counts, "collision_rate": rate, "seconds": round(time.time() - t, 1)}
        print(f"{scene:9s} straight-at-goal: {counts}  collision rate {100 * rate:.0f}%")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
