"""Other people's trainers on the Gymnasium env, as docs/interop.md shows them: Stable-Baselines3's
SAC (PyTorch) on the single env and skrl's SAC (its JAX backend) on the vector env, each for a
small step budget, then each final policy scored deterministically by our evaluator on the
committed suburban scene (Table I's row: ``--episodes`` episodes, seed 0).

    python -m experiments.interop_trainers --steps 20000 --out experiments/results/interop_trainers.json

Neither package is a dependency of xuav_jax (docs/interop.md gives the CPU-only install lines); the script
says which one it could not import and runs the other.  The settings are each library's
defaults but for the step budget, ``learning_starts``/``random_timesteps`` of 1,000 and a
2 x 256 network (ours).  Writes the JSON after each trainer.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
TRAINERS = ("sb3_sac", "skrl_sac")


def sb3_sac(steps: int, seed: int):
    """SB3's SAC on ``gymnasium.make("xuav_jax/UavNav-v0")``; the deterministic policy (obs (N, F) -> (N, 2))."""
    import gymnasium
    import torch
    from stable_baselines3 import SAC

    import xuav_jax.interop.gymnasium  # noqa: F401  (registers xuav_jax/UavNav-v0)

    torch.set_num_threads(1)  # the env steps on JAX on the same cores (docs/interop.md)
    env = gymnasium.make("xuav_jax/UavNav-v0", scene="suburban")
    model = SAC("MlpPolicy", env, learning_starts=1000, policy_kwargs={"net_arch": [256, 256]}, seed=seed, verbose=0)
    model.learn(total_timesteps=steps)
    return lambda obs: model.predict(np.asarray(obs), deterministic=True)[0]


def skrl_sac(steps: int, seed: int, num_envs: int = 8):
    """skrl's SAC (JAX) on ``gymnasium.make_vec("xuav_jax/UavNav-v0", autoreset_mode="SameStep")``
    (skrl stores every step as a transition: SAME_STEP has no reset rows), its time-limit rows
    bootstrapping from their own final observation (``skrl_time_limits``); the deterministic policy."""
    import gymnasium
    from skrl import config
    from skrl.agents.jax.sac import SAC, SAC_CFG
    from skrl.envs.wrappers.jax import wrap_env
    from skrl.memories.jax import RandomMemory
    from skrl.trainers.jax import SequentialTrainer, SequentialTrainerCfg
    from skrl.utils.model_instantiators.jax import deterministic_model, gaussian_model

    import xuav_jax.interop.gymnasium  # noqa: F401  (registers xuav_jax/UavNav-v0)
    from xuav_jax.interop.trainers import skrl_time_limits

    config.jax.key = seed
    env = wrap_env(gymnasium.make_vec("xuav_jax/UavNav-v0", num_envs=num_envs, scene="suburban", autoreset_mode="SameStep"))
    net = [{"name": "net", "input": "OBSERVATIONS", "layers": [256, 256], "activations": "relu"}]
    critic = dict(observation_space=env.observation_space, action_space=env.action_space,
                  network=[{**net[0], "input": "concatenate([OBSERVATIONS, ACTIONS])"}], output="ONE")
    models = {"policy": gaussian_model(observation_space=env.observation_space, action_space=env.action_space,
                                       network=net, output="ACTIONS", clip_actions=True),
              **{k: deterministic_model(**critic) for k in ("critic_1", "critic_2", "target_critic_1", "target_critic_2")}}
    for m in models.values():
        m.init_state_dict(role="")
    memory = RandomMemory(memory_size=max(steps // num_envs, 1000), num_envs=num_envs)
    agent = skrl_time_limits(SAC(models=models, memory=memory, observation_space=env.observation_space,
                                 action_space=env.action_space,
                                 cfg=SAC_CFG(random_timesteps=1000 // num_envs, learning_starts=1000 // num_envs)))
    SequentialTrainer(env=env, agents=agent, cfg=SequentialTrainerCfg(timesteps=steps // num_envs, headless=True,
                                                                       disable_progressbar=True)).train()
    policy = models["policy"]

    def act(obs):
        _, outputs = policy.act({"observations": np.asarray(obs, np.float32)}, role="policy")
        return np.clip(np.asarray(outputs["mean_actions"]), -1, 1)

    return act


def score(act, episodes: int, seed: int) -> dict:
    """Table I's row of ``act`` on the committed suburban scene (our rollout engine, deterministic)."""
    import jax

    from xuav_jax.sim.env import SUCCESS, make_env
    from xuav_jax.sim.rollout import outcome_counts, run_episodes

    env = make_env("suburban")
    out = run_episodes(env, lambda obs: jax.pure_callback(lambda o: np.asarray(act(o), np.float32),
                                                          jax.ShapeDtypeStruct(obs.shape[:-1] + (2,), np.float32), obs),
                       episodes, seed=seed)
    return {"success_rate": float((out["outcome"] == SUCCESS).mean()), "counts": outcome_counts(out["outcome"]),
            "mean_return": float(out["return"].mean())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.interop_trainers", description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=20_000, help="env steps per trainer (default 20,000)")
    p.add_argument("--trainers", default=",".join(TRAINERS), help=f"comma-separated, of {','.join(TRAINERS)}")
    p.add_argument("--episodes", type=int, default=100, help="committed-scene episodes of the final policy (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS / "interop_trainers.json"))
    args = p.parse_args(argv)
    trainers = [t for t in args.trainers.split(",") if t]
    if not trainers or any(t not in TRAINERS for t in trainers) or args.steps < 1000 or args.episodes < 1:
        p.error(f"--trainers takes a subset of {','.join(TRAINERS)}; --steps >= 1000; --episodes >= 1")
    from xuav_jax.files import portable_command
    from xuav_jax.machine import fingerprint

    result = {"command": portable_command("experiments.interop_trainers", argv if argv is not None else sys.argv[1:]),
              "machine": fingerprint(), "steps": args.steps, "results": {}}
    for name in trainers:
        t0 = time.perf_counter()
        try:
            act = {"sb3_sac": sb3_sac, "skrl_sac": skrl_sac}[name](args.steps, args.seed)
        except ModuleNotFoundError as e:
            result["results"][name] = {"skipped": f"not installed: {e.name}"}
            print(f"{name}: skipped ({e.name} is not installed)", flush=True)
            continue
        train_s = time.perf_counter() - t0
        row = score(act, args.episodes, args.seed)
        result["results"][name] = {"train_wall_clock_s": round(train_s, 1), **row}
        print(f"{name}: {args.steps:,} env steps in {train_s:.0f} s; committed suburban success "
              f"{row['success_rate']:.2f} over {args.episodes} episodes {row['counts']}", flush=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
