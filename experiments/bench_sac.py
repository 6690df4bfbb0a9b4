"""SAC gradient updates per second at several batch sizes, inside the real training iteration.

``python -m experiments.bench_sac [--batch-sizes 256,4096,16384]`` builds the trainer on the
suburban env with few envs (``--num-envs``) and many updates per iteration, so the update
dominates; after a warm-up call it times whole jitted calls (replay filled with real
transitions first).  Writes ``experiments/results/bench_sac.json`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.bench_sac", description=__doc__.split("\n\n")[0])
    p.add_argument("--batch-sizes", default="256,4096,16384", help="comma-separated batch sizes")
    p.add_argument("--num-envs", type=int, default=16, help="envs stepped per iteration")
    p.add_argument("--updates", type=int, default=32, help="updates per iteration")
    p.add_argument("--calls", type=int, default=3, help="timed calls per batch size")
    p.add_argument("--out", default=str(RESULTS / "bench_sac.json"), help="result JSON path")
    args = p.parse_args(argv)
    try:
        batch_sizes = [int(x) for x in args.batch_sizes.split(",") if x]
    except ValueError:
        p.error(f"--batch-sizes must be comma-separated integers, got {args.batch_sizes!r}")
    if not batch_sizes or min(batch_sizes) < 1 or min(args.num_envs, args.updates, args.calls) < 1:
        p.error("--batch-sizes, --num-envs, --updates and --calls must be positive")
    import jax

    from xuav_jax import tree
    from xuav_jax.config import PRESETS
    from xuav_jax.sac.training import make_trainer
    from xuav_jax.sim.env import make_env

    env = make_env("suburban")
    dev = jax.devices()[0]
    sac = PRESETS["cpu"].sac  # the networks the timed updates train, as the preset sets them
    nets = ", ".join(f"{k} {getattr(sac, k)}" for k in ("actor_hidden", "critic_hidden", "num_critics", "critic_layer_norm")
                     if hasattr(sac, k))
    out = {"command": portable_command("experiments.bench_sac", sys.argv[1:] if argv is None else argv),
           "device": f"{dev.platform}: {dev.device_kind}", "networks": nets + " (the cpu preset)",
           "settings": {"scene": "suburban", "num_envs": args.num_envs, "updates_per_iteration": args.updates,
                        "iterations_per_call": 10, "timed_calls": args.calls, "jax": jax.__version__},
           "rows": []}
    for bs in batch_sizes:
        cfg = tree.replace(PRESETS["cpu"], {"train.num_envs": args.num_envs, "train.updates_per_iteration": args.updates,
                                            "train.iterations_per_call": 10, "sac.batch_size": bs, "train.learning_starts": 0,
                                            "train.replay_capacity": max(4 * bs, 65536)})
        tr = make_trainer(env, cfg.train, cfg.sac)
        ts = tr.init(jax.random.PRNGKey(0))
        ts, es, buf = tr.reset(ts)
        # Fill the replay beyond one batch with real transitions before timing.
        t_fill = time.perf_counter()
        while int(buf.size) < bs:
            ts, es, buf, _ = tr.train_call(ts, es, buf)
        print(f"batch {bs}: compiled and filled the replay ({int(buf.size)} rows) in "
              f"{time.perf_counter() - t_fill:.1f} s", flush=True)
        for _ in range(2):
            ts, es, buf, s = tr.train_call(ts, es, buf)
        jax.block_until_ready(ts)
        t0 = time.perf_counter()
        for _ in range(args.calls):
            ts, es, buf, s = tr.train_call(ts, es, buf)
        jax.block_until_ready(ts)
        dt = time.perf_counter() - t0
        updates = args.calls * 10 * args.updates
        row = {"batch_size": bs, "updates_per_s": updates / dt, "ms_per_update": 1e3 * dt / updates,
               "samples_per_s": updates * bs / dt}
        out["rows"].append(row)
        print(f"batch {bs:6d}: {row['updates_per_s']:9.0f} updates/s  {row['ms_per_update']:.3f} ms/update  "
              f"{row['samples_per_s'] / 1e6:.2f} M samples/s", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
