"""Does a short cpu-preset training run give the same bits here as on another machine?

    python -m experiments.repro_check --steps 8000 [--out FILE.json] [--label NAME]
    XLA_FLAGS=--xla_cpu_max_isa=AVX2 python -m experiments.repro_check --steps 8000
    JAX_PLATFORMS=cpu taskset -c 0,1 python3 -m experiments.repro_check --steps 8000   # on a GPU host's CPU

Trains the ``cpu`` preset (seed 0) in-process for ``--steps`` env steps (updates from
``--learning-starts``, no evaluations) and prints one JSON object: the SHA-256 of the policy
parameters (flax msgpack of the state dict) after the first jitted call and at the end, one
hash per call (where two machines part), the SHA-256 of the replay buffer after the first
call (the first call has no updates when ``learning_starts`` exceeds one call's env steps,
so it isolates the MuJoCo MJX simulation), the machine (``xuav_jax.machine.fingerprint``)
and the wall time per training iteration.  Run it on two machines with the same
flags/threads; equal ``final_sha256`` means the same policy.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time

from xuav_jax import cli, machine


def _sha(tree) -> str:
    import jax
    from flax import serialization

    return hashlib.sha256(serialization.msgpack_serialize(serialization.to_state_dict(jax.device_get(tree)))).hexdigest()


def run(steps: int, learning_starts: int, seed: int = 0) -> dict:
    import jax

    from xuav_jax import tree
    from xuav_jax.config import preset
    from xuav_jax.sac.training import make_trainer
    from xuav_jax.sim.env import make_env

    config = preset("cpu")
    for path, value in (("train.total_env_steps", steps), ("train.learning_starts", learning_starts),
                        ("train.eval_every_steps", 0), ("train.eval_episodes", 0), ("train.seed", seed)):
        config = tree.replace(config, path, value)
    t0 = time.perf_counter()
    env = make_env(config.env)
    trainer = make_trainer(env, config.train, config.sac)
    ts = trainer.init(jax.random.PRNGKey(config.train.seed))
    ts, env_state, buffer = trainer.reset(ts)
    jax.block_until_ready(ts)
    setup_s = time.perf_counter() - t0
    calls, hashes, first_buffer = [], [], None
    iters = config.train.iterations_per_call
    while int(ts.env_steps) < steps:
        replay_before = int(buffer.size)
        t = time.perf_counter()
        ts, env_state, buffer, summary = trainer.train_call(ts, env_state, buffer)
        jax.block_until_ready((ts, summary))
        dt = time.perf_counter() - t
        calls.append({"env_steps": int(ts.env_steps), "seconds": round(dt, 4),
                      "updating": replay_before >= max(config.sac.batch_size, learning_starts),
                      "finite": bool(summary["finite"])})
        hashes.append(_sha(trainer.policy_params(ts)))
        if first_buffer is None:
            first_buffer = _sha(buffer.data)
    timed = calls[1:]  # the first call includes compilation
    updating = [c for c in timed if c["updating"]]

    def ms(rows):
        return round(1000 * sum(c["seconds"] for c in rows) / (iters * len(rows)), 3) if rows else None

    return {
        "steps": int(ts.env_steps), "learning_starts": learning_starts, "seed": seed,
        "first_call_sha256": hashes[0], "final_sha256": hashes[-1],
        "first_call_buffer_sha256": first_buffer, "call_sha256": hashes,
        "setup_s": round(setup_s, 2), "first_call_s": calls[0]["seconds"],
        "ms_per_iteration": ms(updating), "ms_per_iteration_no_updates": ms([c for c in timed if not c["updating"]]),
        "calls": calls,
    }


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.repro_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=cli.positive, default=8000, help="env steps to train (default 8000)")
    p.add_argument("--learning-starts", type=cli.non_negative, default=2000, help="env steps before updates (default 2000)")
    p.add_argument("--seed", type=cli.seed, default=0)
    p.add_argument("--label", default="", help="a name for this variation, stored in the JSON")
    p.add_argument("--out", help="also write the JSON here")
    args = p.parse_args(argv)
    fp = machine.fingerprint(backend=False)  # before jax initialises (XLA_FLAGS as the backend sees it)
    result = {"label": args.label, **run(args.steps, args.learning_starts, args.seed)}
    import jax

    fp["backend"] = jax.default_backend()
    result["machine"] = fp
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
