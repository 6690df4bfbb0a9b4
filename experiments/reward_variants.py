"""Does a reward constant the paper leaves open change how often the policy crashes?

``python -m experiments.reward_variants --variants alpha3=1.0 crash_penalty=-50 [--budget-s 600]``
trains the cpu preset (nine suburban layouts, selection on validation layouts 4-6) once per
variant, each a set of :class:`xuav_jax.reward.RewardConfig` overrides of the defaults (``NAME=VALUE``,
several joined by ``,``), for the same wall-clock budget and seed, and reports each run's
evaluations on the validation layouts and its chosen policy.  The paper gives the terminal
values, d_crash and the 10 m range of eq. (5) but not alpha_1..alpha_5 or iota; the crashes
that remain (see the closing notes of issue 4) are side passes within 1.5 m of poles and
canopies at full speed, where eq. (5)'s punishment (alpha3 = 0.5) is smaller than eq. (3)'s
progress reward (+0.67 per step at 8 m/s).  A run whose ``result.json`` exists is read, not
rerun; each run folder keeps the constants it trained with (``reward.json``).  Writes
``experiments/results/reward_variants.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def _variant(text: str) -> dict:
    from xuav_jax.reward import RewardConfig

    names = {f.name for f in dataclasses.fields(RewardConfig)}
    out = {}
    for item in text.split(","):
        if item == "base":
            continue
        name, sep, value = item.partition("=")
        if not sep or name not in names:
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME a RewardConfig field, got {item!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: the value must be a number") from None
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.reward_variants", description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", nargs="+", required=True, help="RewardConfig overrides per run, e.g. alpha3=1.0 (or base)")
    p.add_argument("--budget-s", type=float, default=600.0, help="training wall clock per run")
    p.add_argument("--eval-every-s", type=float, default=150.0, help="seconds between validation evaluations")
    p.add_argument("--seed", type=int, default=0, help="training seed (the same for every run)")
    p.add_argument("--runs-dir", default="runs/reward", help="where the runs go")
    p.add_argument("--out", default=str(RESULTS / "reward_variants.json"), help="result JSON path")
    args = p.parse_args(argv)
    try:
        variants = [(text, _variant(text)) for text in args.variants]
    except argparse.ArgumentTypeError as e:
        p.error(str(e))
    if args.budget_s <= 0 or args.eval_every_s <= 0:
        p.error("--budget-s and --eval-every-s must be > 0")

    from xuav_jax.env import make_env, make_tiled_env
    from xuav_jax.reward import RewardConfig
    from xuav_jax.sac import config as cfg
    from xuav_jax.train import run_training

    config = cfg.replace_flat(cfg.PRESETS["cpu"], time_budget_s=args.budget_s, eval_every_s=args.eval_every_s,
                              seed=args.seed)
    select_env = make_tiled_env("suburban", config.select_scene_seeds)
    rows = []
    for text, overrides in variants:
        run_dir = Path(args.runs_dir) / text.replace("=", "_").replace(",", "+")
        if (run_dir / "result.json").is_file():
            result = json.loads((run_dir / "result.json").read_text())
        else:
            env = make_env("suburban", layouts=config.layouts, reward=RewardConfig(**overrides))
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "reward.json").write_text(json.dumps(dataclasses.asdict(env.config.reward), indent=1) + "\n")
            result = run_training(env, config, run_dir, env_name="suburban",
                                  command=f"experiments.reward_variants {text}", select_env=select_env)
        reward_config = json.loads((run_dir / "reward.json").read_text())  # the constants it trained with
        card = json.loads((run_dir / "policy.json").read_text())
        rows.append({"variant": text, "reward_overrides": overrides, "reward_config": reward_config, "run_dir": str(run_dir),
                     "validation_curve": result["eval_curve"], "selection_success_rate": card.get("selection_success_rate"),
                     "final_success_rate": result["final_success_rate"], "final_eval": result["final_eval"],
                     "env_steps": result["env_steps"], "policy_env_steps": result["policy_env_steps"]})
        print(f"{text}: validation {[round(x, 3) for x in result['eval_curve']['success_rate']]}, "
              f"final {result['final_success_rate']}", flush=True)
        Path(args.out).write_text(json.dumps({
            "command": "python -m experiments.reward_variants " + " ".join(argv if argv is not None else sys.argv[1:]),
            "config": cfg.to_dict(config), "runs": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
