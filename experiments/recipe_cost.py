"""Two training recipes side by side in one process: XLA's FLOPs, updates, env steps and the
seconds of their training calls, timed in alternating rounds on the same machine.

``python -m experiments.recipe_cost [--old old.json] [--new new.json] [--rounds 6] [--calls 5]``

``--old`` / ``--new``: a recipe as a JSON object of config overrides by path on the ``cpu``
preset (``{"sac.actor_hidden": [256, 256]}``), or the name of a preset; default: the recipe of
``results/train_cpu_720k.json`` (the 720k-step recipe before the 128-wide networks) against
today's ``cpu`` preset.  For each recipe: the FLOPs of one update and of one env iteration
(``Trainer.training_flops``), the whole run's training FLOPs (every iteration and update the
budget makes), and the seconds of one training call after compilation; the calls alternate,
old then new, ``--rounds`` times, and the median of each counts, so a change of machine load
hits both.  Writes ``experiments/results/recipe_cost.json``.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from xuav_jax import cli, tree
from xuav_jax import config as cfg
from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, portable_command
from xuav_jax.machine import fingerprint
from xuav_jax.sac.loop import make_environments, training_flops
from xuav_jax.sac.training import make_trainer, planned_updates

RESULTS = Path(__file__).resolve().parent / "results"
OLD = {"sac.actor_hidden": [256, 256], "sac.critic_hidden": [256, 256]}
"""the 720k-step recipe of 2026-12-18 as overrides of today's cpu preset (it differs by the widths alone)"""


def recipe(text: str | None, default) -> tuple[cfg.Config, dict]:
    """The config of ``--old``/``--new`` and the overrides it was made of."""
    if text is None:
        overrides = default
    elif text in cfg.PRESETS:
        return cfg.preset(text), {"preset": text}
    else:
        try:
            overrides = json.loads(Path(text).read_text()) if Path(text).is_file() else json.loads(text)
        except ValueError as e:
            raise UsageError(f"a recipe is a preset name, a JSON object or a JSON file: {e}") from None
    config = cfg.preset("cpu")
    for path, value in overrides.items():
        config = tree.replace(config, path, tuple(value) if isinstance(value, list) else value)
    return config, overrides


def budget(config: cfg.Config) -> dict:
    """Calls, iterations, updates and env steps the step budget makes."""
    t = config.train
    calls = -(-t.total_env_steps // (t.num_envs * t.iterations_per_call))
    return {"calls": calls, "iterations": calls * t.iterations_per_call, "updates": planned_updates(t, config.sac),
            "env_steps": calls * t.iterations_per_call * t.num_envs}


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.recipe_cost", description=__doc__.split("\n\n")[0])
    p.add_argument("--old", default=None, help="the old recipe (default: the 256-wide 720k recipe)")
    p.add_argument("--new", default=None, help="the new recipe (default: the cpu preset)")
    p.add_argument("--rounds", type=cli.positive, default=6, help="alternating timing rounds (default 6)")
    p.add_argument("--calls", type=cli.positive, default=5, help="training calls timed per recipe and round (default 5)")
    p.add_argument("--out", default=str(RESULTS / "recipe_cost.json"), help="result JSON")

    def run(args) -> int:
        recipes = {"old": recipe(args.old, OLD), "new": recipe(args.new, {})}
        state, out = {}, {}
        for name, (config, overrides) in recipes.items():
            env, _, _ = make_environments("suburban", config)
            trainer = make_trainer(env, config.train, config.sac, num_seeds=1, seed_axis=True)
            carry = trainer.reset(trainer.init(jnp.stack([jax.random.PRNGKey(0)])))
            cost = trainer.training_flops(*carry)
            b = budget(config)
            # past learning_starts, so every timed call makes its updates
            warm = -(-config.train.learning_starts // (config.train.num_envs * config.train.iterations_per_call)) + 1
            for _ in range(warm):
                carry = trainer.train_call(*carry)[:3]
            jax.block_until_ready(carry)
            state[name] = (trainer, carry)
            out[name] = {"overrides": overrides, **b, **training_flops(cost, b["iterations"], b["updates"]),
                         "config": {k: tree.get(config, k) for k in ("sac.actor_hidden", "sac.critic_hidden", "sac.batch_size",
                                                                     "train.updates_per_iteration", "train.num_envs",
                                                                     "train.total_env_steps")},
                         "call_seconds": []}
            print(f"{name}: {out[name]['training_flops'] / 1e12:.1f} TFLOP over {b['updates']:,} updates "
                  f"({cost['update_flops'] / 1e6:.0f} MFLOP each) and {b['env_steps']:,} env steps", flush=True)
        for _ in range(args.rounds):
            for name, (trainer, carry) in state.items():
                t0 = time.perf_counter()
                for _ in range(args.calls):
                    carry = trainer.train_call(*carry)[:3]
                jax.block_until_ready(carry)
                out[name]["call_seconds"].append((time.perf_counter() - t0) / args.calls)
                state[name] = (trainer, carry)
        for name, row in out.items():
            row["median_call_s"] = statistics.median(row["call_seconds"])
            row["training_calls_s"] = row["median_call_s"] * row["calls"]
            print(f"{name}: {row['median_call_s'] * 1e3:.0f} ms a call, {row['training_calls_s']:.0f} s of training calls "
                  f"for the budget, {row['training_flops'] / row['training_calls_s'] / 1e9:.0f} GFLOP/s", flush=True)
        ratio = out["new"]["training_flops"] / out["old"]["training_flops"]
        print(f"new / old: {ratio:.2f} of the FLOPs, {out['new']['training_calls_s'] / out['old']['training_calls_s']:.2f} "
              "of the training calls' seconds")
        atomic_write_bytes(args.out, (json.dumps({
            "command": portable_command("experiments.recipe_cost", sys.argv[1:] if argv is None else argv),
            "machine": fingerprint(), "flops_ratio": ratio, "recipes": out}, indent=2) + "\n").encode())
        return 0

    return cli.main(run, p, argv)


if __name__ == "__main__":
    sys.exit(main())
