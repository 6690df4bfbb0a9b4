"""Fly every checkpoint of training runs off-line on validation layouts of both kinds, and judge the pick.

``python -m experiments.checkpoint_validation RUN_DIR [RUN_DIR ...] [--episodes 1000] [--out F]``

Each run keeps every policy its evaluations during training scored (``evaluated/policy_<step>``,
:mod:`xuav_jax.sac.selection`) and ships one of them (``policy.json``'s ``env_steps``).  Every
such checkpoint flies the same ``--episodes`` episodes on suburban validation layouts
``--suburban`` (default 9-16: apart from the in-run selection's 4-8 and from every Table I row)
and the same ``--episodes`` on urban validation layouts ``--urban`` (default 4-11; urban is
unseen by training and by the in-run pick); the paper's centre start, the deterministic policy.

For each run it reports every checkpoint's rates, the best checkpoint (pooled over both kinds),
the shipped one, and ``shipped - best`` in points: the issue's bar is that the pick is within one
point of its run's best checkpoint.  How many episodes: near 98% success a rate over 2,000
episodes (1,000 per kind) has a standard error of 0.31 points; two checkpoints fly the same
episodes, so their difference's standard error is at most 0.44 points and a one-point gap is at
least 2.3 of them.  It also scores selection rules over the same flights (``--rules``): what each
rule would have shipped from the run's own in-run scores (``evals.json``) and that policy's
off-line rate, so rules are compared over seeds on validation only.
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
KEY_SALT = 0xC4EC  # reset keys of these flights: apart from training's evaluations, the tables' and recipe_validation's


def _layouts(text: str, flag: str) -> list[int]:
    try:
        a, sep, b = text.partition("-")
        seeds = list(range(int(a), int(b) + 1)) if sep else [int(s) for s in text.split(",") if s]
    except ValueError:
        raise UsageError(f"{flag} takes a range A-B or comma-separated integers, got {text!r}") from None
    bad = [s for s in seeds if s in UNSEEN_LAYOUTS or s <= 0 or s >= TRAINING_LAYOUT_SEED]
    if bad or not seeds:
        raise UsageError(f"{flag} must be validation layouts (not 0, {', '.join(map(str, UNSEEN_LAYOUTS))} "
                             f"or >= {TRAINING_LAYOUT_SEED}), got {text!r}")
    return seeds


def _checkpoints(run: Path, shipped_only: bool = False) -> list[tuple[int, Path]]:
    found = sorted((int(p.stem.split("_")[-1]), p) for p in (run / "evaluated").glob("policy_*.msgpack"))
    if shipped_only:
        shipped = json.loads((run / "policy.json").read_text())["env_steps"]
        found = [(step, p) for step, p in found if step == shipped]
    if not found:
        raise UsageError(f"{run}: no evaluated/policy_*.msgpack (a run of a recipe with evaluations during training keeps them)")
    return found


def rule_pick(evals: list[dict], tolerance: float) -> int:
    """The env step the in-run rule ships: the latest evaluation within ``tolerance`` of the best (:mod:`xuav_jax.sac.selection`)."""
    top = max(e["success_rate"] for e in evals)
    return [e["env_steps"] for e in evals if e["success_rate"] >= top - tolerance - 1e-12][-1]


RULES = {"best (tolerance 0)": lambda ev: rule_pick(ev, 0.0),
         "latest within 1 point": lambda ev: rule_pick(ev, 0.01),
         "latest within 1.5 points (the recipe's)": lambda ev: rule_pick(ev, 0.015),
         "latest within 2 points": lambda ev: rule_pick(ev, 0.02),
         "last": lambda ev: ev[-1]["env_steps"]}
"""selection rules judged over the same flights: each maps a run's in-run scores to the env step it ships"""


def fly(envs: dict, paths: list[Path], episodes: int) -> dict[str, np.ndarray]:
    """Per scene kind: each policy's success rate (K,) over the same ``episodes`` episodes, in one rollout."""
    params = [load_policy_params(p, envs["suburban"].observation_size, NUM_ACTIONS)[0] for p in paths]
    stacked = jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *params)
    keys = episode_keys([0] * len(paths), KEY_SALT, episodes)  # every policy flies the same episodes
    out = {}
    for kind, env in envs.items():
        rows = success_rates(env, stacked, episodes, keys)
        out[kind] = {"success_rate": np.array([r["success_rate"] for r in rows]), "counts": [r["counts"] for r in rows]}
    return out


def judge(runs: list[Path], suburban: list[int], urban: list[int], episodes: int, notify=print, done=None, save=None,
          shipped_only: bool = False) -> dict:
    """Every run's checkpoints flown and judged; ``done``: earlier results by run name (kept when
    their checkpoints are the same), ``save(partial)``: called after each run (a killed job keeps them)."""
    envs = {"suburban": make_env(EnvConfig(scene="suburban"), seeds=suburban).fixed_start(),
            "urban": make_env(EnvConfig(scene="urban"), seeds=urban).fixed_start()}
    out = []
    for run in runs:
        ckpts = _checkpoints(run, shipped_only)
        earlier = (done or {}).get(portable(run))
        if earlier and [r["env_steps"] for r in earlier["checkpoints"]] == [s for s, _ in ckpts]:
            out.append(earlier)
            continue
        shipped = json.loads((run / "policy.json").read_text())["env_steps"]
        evals = json.loads((run / "evals.json").read_text())
        flown = fly(envs, [p for _, p in ckpts], episodes)
        rows = []
        for k, (step, _) in enumerate(ckpts):
            s, u = float(flown["suburban"]["success_rate"][k]), float(flown["urban"]["success_rate"][k])
            rows.append({"env_steps": step, "suburban": s, "urban": u, "pooled": (s + u) / 2,
                         "suburban_counts": flown["suburban"]["counts"][k], "urban_counts": flown["urban"]["counts"][k],
                         "in_run": next((e["success_rate"] for e in evals if e["env_steps"] == step), None)})
        by_step = {r["env_steps"]: r for r in rows}
        best = max(rows, key=lambda r: (r["pooled"], r["env_steps"]))
        picked = by_step[shipped]
        rules = {name: {"env_steps": rule(evals), **{k: by_step[rule(evals)][k] for k in ("suburban", "urban", "pooled")}}
                 for name, rule in RULES.items() if rule(evals) in by_step}
        out.append({"run": portable(run), "checkpoints": rows, "shipped_env_steps": shipped, "best_env_steps": best["env_steps"],
                    "shipped_pooled": picked["pooled"], "best_pooled": best["pooled"],
                    "shipped_minus_best_points": round(100 * (picked["pooled"] - best["pooled"]), 2), "rules": rules})
        notify(f"{run.name}: shipped {shipped:,} ({100 * picked['pooled']:.2f}%: suburban {100 * picked['suburban']:.1f}, urban "
               f"{100 * picked['urban']:.1f}), best {best['env_steps']:,} ({100 * best['pooled']:.2f}%); "
               + ", ".join(f"{r['env_steps'] // 1000}k {100 * r['suburban']:.1f}/{100 * r['urban']:.1f}" for r in rows))
        if save is not None:
            save({"runs": out, "complete": False})
    return {"complete": True, "runs": out, "shipped": _summary([r["shipped_pooled"] for r in out],
                                                                [r["shipped_pooled"] - r["best_pooled"] for r in out]),
            "rules": {name: _summary([r["rules"][name]["pooled"] for r in out],
                                     [r["rules"][name]["pooled"] - r["best_pooled"] for r in out])
                      for name in RULES if all(name in r["rules"] for r in out)},
            "shipped_minus_best_points": {"min": min(r["shipped_minus_best_points"] for r in out),
                                          "median": float(np.median([r["shipped_minus_best_points"] for r in out]))}}


def _summary(pooled: list[float], gap: list[float]) -> dict:
    return {"pooled_min": min(pooled), "pooled_median": float(np.median(pooled)), "pooled_mean": float(np.mean(pooled)),
            "minus_best_points_min": round(100 * min(gap), 2), "within_one_point": sum(g >= -0.01 - 1e-9 for g in gap)}


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.checkpoint_validation", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders (runs/<name>) of one seed each")
    p.add_argument("--suburban", default="9-16", help="suburban validation layouts (default 9-16)")
    p.add_argument("--urban", default="4-11", help="urban validation layouts (default 4-11)")
    p.add_argument("--episodes", type=cli.positive, default=1000, help="episodes per scene kind and checkpoint (default 1000)")
    p.add_argument("--shipped-only", action="store_true", help="fly each run's shipped policy only (a recipe comparison)")
    p.add_argument("--out", default=str(RESULTS / "checkpoint_validation.json"), help="result JSON")
    p.add_argument("--candidate", default=None, help="what these runs' recipe is, in a few words (kept in --out; default: what it holds)")

    def run(args) -> int:
        runs = [Path(r) for r in args.runs]
        missing = [str(r) for r in runs if not (r / "policy.json").is_file() or not (r / "evals.json").is_file()]
        if missing:
            raise UsageError(f"not a finished run folder (policy.json and evals.json): {', '.join(missing)}")
        if len(set(r.resolve() for r in runs)) < len(runs):
            raise UsageError("a run folder is named twice")
        suburban, urban = _layouts(args.suburban, "--suburban"), _layouts(args.urban, "--urban")
        head = {"command": portable_command("experiments.checkpoint_validation", sys.argv[1:] if argv is None else argv),
                "suburban_layouts": suburban, "urban_layouts": urban, "episodes_per_scene": args.episodes, "key_salt": KEY_SALT,
                "difference_standard_error_at_most": math.sqrt(2 * 0.98 * 0.02 / (2 * args.episodes)), "shipped_only": args.shipped_only}
        out = Path(args.out)
        previous = json.loads(out.read_text()) if out.is_file() else {}
        if args.candidate or previous.get("candidate"):  # what the runs are, for docs/recipe.md's candidates table
            head = {"candidate": args.candidate or previous["candidate"], **head}
        same = all(previous.get(k) == head[k] for k in ("suburban_layouts", "urban_layouts", "episodes_per_scene", "key_salt", "shipped_only"))
        done = {r["run"]: r for r in previous.get("runs", [])} if same else {}

        def save(result):
            atomic_write_bytes(out, (json.dumps({**head, **result}, indent=2) + "\n").encode())

        result = judge(runs, suburban, urban, args.episodes, done=done, save=save, shipped_only=args.shipped_only)
        for name, row in {"shipped": result["shipped"], **result["rules"]}.items():
            print(f"rule {name}: pooled min {100 * row['pooled_min']:.2f}%, median {100 * row['pooled_median']:.2f}%; "
                  f"{row['within_one_point']}/{len(runs)} runs within one point of their best checkpoint")
        save(result)
        return 0

    return cli.main(run, p, argv)


if __name__ == "__main__":
    sys.exit(main())
