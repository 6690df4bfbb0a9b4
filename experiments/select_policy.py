"""Pick the policy to ship by its success on validation layouts that no table reports.

``python -m experiments.select_policy --candidates runs/a/policy.msgpack,runs/b/policy.msgpack
[--seeds 4,5,6]`` scores every candidate with the deterministic policy on 100 episodes of each
suburban layout in ``--seeds`` (never trained on: training uses the committed layout and seeds
1000+; never reported: the evaluation table uses seeds 1-3 and the urban scene) and names the
one with the highest mean.  Selecting on the reported layouts would inflate the reported
numbers; these validation layouts keep the table honest.  Writes
``experiments/results/policy_selection.json``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"
REPORTED_SEEDS = {1, 2, 3}  # experiments.eval_all's unseen layouts


def main(argv=None) -> int:
    from xuav_jax import cli
    from xuav_jax.config import Config
    from xuav_jax.errors import UsageError
    from xuav_jax.sim.env import EnvConfig

    p = cli.OneLineParser(prog="python -m experiments.select_policy", description=__doc__.split("\n\n")[0])
    p.add_argument("--candidates", required=True, help="comma-separated policy files (policy.msgpack)")
    p.add_argument("--seeds", default="4,5,6", help="comma-separated suburban validation layout seeds")
    p.add_argument("--episodes", type=int, default=100, help="episodes per layout")
    cli.add_config_arguments(p, Config(), own={"env.scene": "the suburban scene", "env.scene_seed": "--seeds"})
    p.add_argument("--out", default=str(RESULTS / "policy_selection.json"), help="result JSON path")
    args = p.parse_args(argv)
    paths = [c for c in args.candidates.split(",") if c]
    missing = [c for c in paths if not Path(c).is_file()]
    if not paths or missing:
        p.error(f"no such policy file: {', '.join(missing) or '(none given)'}")
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        p.error(f"--seeds must be comma-separated integers, got {args.seeds!r}")
    if not seeds or any(s < 0 or s in REPORTED_SEEDS or s >= 1000 for s in seeds):
        p.error("validation seeds must be non-negative, not 1-3 (reported) and below 1000 (trained on)")
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    from xuav_jax.flight.table import evaluate

    try:
        config = cli.configured(args, Config(env=EnvConfig(scene="suburban"))).env
    except UsageError as e:
        p.error(str(e))

    scores = []
    for path in paths:
        rates, counts = {}, []
        for seed in seeds:
            row = evaluate(dataclasses.replace(config, scene_seed=seed), args.episodes, 0, "sac", path,
                           Path("runs") / "select" / f"s{seed}", quiet=True, plot=False)
            rates[str(seed)] = row["success_rate"]
            counts.append(row["counts"])
        mean = sum(rates.values()) / len(rates)
        total = {k: sum(c[k] for c in counts) for k in counts[0]}
        scores.append({"policy": path, "success_by_seed": rates, "mean": mean, "counts": total})
        print(f"{path}: {rates} mean {100 * mean:.1f}% {total}", flush=True)
    best = max(scores, key=lambda s: s["mean"])
    Path(args.out).write_text(json.dumps({
        "command": portable_command("experiments.select_policy", sys.argv[1:] if argv is None else argv),
        "validation": {"scene": "suburban", "seeds": seeds, "episodes": args.episodes, "seed": 0,
                       "overrides": args.overrides},
        "candidates": scores, "chosen": best["policy"]}, indent=2) + "\n")
    print(f"chosen: {best['policy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
