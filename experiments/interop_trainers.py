"""Other people's trainers on the Gymnasium env, as docs/interop.md shows them, each for a fixed
wall clock: Stable-Baselines3's SAC (PyTorch) on the single env and skrl's SAC (its JAX backend)
on the SAME_STEP vector env through ``xuav_jax.interop.trainers.skrl_time_limits``.

    taskset -c 1 python -m experiments.interop_trainers --trainers sb3_sac --budget-s 900
    taskset -c 1 python -m experiments.interop_trainers --trainers skrl_sac --budget-s 900
    python -m experiments.interop_trainers --smoke          # both at a toy size (a test that it runs; not a result)

Each trainer learns until ``--budget-s`` seconds of *training* wall clock have passed (env build
and compilation included, its evaluations excluded: the clock stops while one runs).  Every
``--eval-every-s`` seconds of that clock the deterministic policy is scored by our evaluator
(``xuav_jax.sim.rollout.run_episodes``) on the committed suburban scene, ``--eval-episodes``
episodes of seed ``--seed``; the final policy is scored on ``--episodes`` (Table I's row: 100
episodes, seed 0).  The settings are the page's blocks: each library's defaults but for
``learning_starts``/``random_timesteps`` of 1,000 env steps and a 2 x 256 network; skrl on 8
envs; SB3 with one torch thread.  SB3's replay is its default 1M env steps (the whole run);
skrl's is ``--skrl-memory`` env steps (default 100,000): skrl 2.1's JAX memory adds a step by a
jitted copy of the whole buffer (no donation), 95 ms for one 1M x 29 tensor on this CPU, and a
1M-step memory left skrl 2,952 env steps in its first 150 s.  Neither writes logs or checkpoints.

The JSON is rewritten after every evaluation (a killed run keeps what it measured), merged with
the other trainer's entry when ``--out`` already holds one, and a plot of success against
training wall clock (with the fly-straight baseline of ``results/table.json``) goes beside it.
Neither package is a dependency of xuav_jax (docs/interop.md gives the CPU-only install lines);
a trainer whose package is missing is recorded as skipped.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from xuav_jax import cli

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
TABLE = ROOT / "results" / "table.json"
TRAINERS = ("sb3_sac", "skrl_sac")
LEARNING_STARTS = 1000  # env steps of random actions before the first update (the page's blocks)
SKRL_NUM_ENVS = 8
SMOKE = dict(budget_s=45.0, eval_every_s=20.0, eval_episodes=4, episodes=8, skrl_memory=20_000)


class BudgetSpent(Exception):
    """Raised inside skrl's loop once the training clock has passed the budget: it stops the trainer."""


_POLICY = [None]  # the policy the evaluator's callback calls: one traced program for every evaluation


def _callback_policy(obs):
    import jax

    return jax.pure_callback(lambda o: np.asarray(_POLICY[0](np.asarray(o)), np.float32),
                             jax.ShapeDtypeStruct(obs.shape[:-1] + (2,), np.float32), obs)


def score(act, episodes: int, seed: int) -> dict:
    """Table I's row of the deterministic ``act`` on the committed suburban scene: our rollout
    engine, episodes ``0..episodes-1`` of ``seed``.  ``act`` is a numpy policy (obs (N, F) ->
    actions (N, 2), called back from the rollout), or ``(policy(params, obs), get_params)`` for a
    JAX one, compiled into the rollout: a JAX policy called back from inside it hung (skrl's, at
    the final 100-episode score; the process sat in a futex wait)."""
    from xuav_jax.sim.env import SUCCESS, make_env
    from xuav_jax.sim.rollout import outcome_counts, run_episodes

    if isinstance(act, tuple):
        policy, get_params = act
        out = run_episodes(make_env("suburban"), policy, episodes, seed=seed, params=get_params())
    else:
        _POLICY[0] = act
        out = run_episodes(make_env("suburban"), _callback_policy, episodes, seed=seed)
    return {"success_rate": float((out["outcome"] == SUCCESS).mean()), "counts": outcome_counts(out["outcome"]),
            "mean_return": float(out["return"].mean())}


class Clock:
    """A trainer's training wall clock (its evaluations excluded), its evaluation points and the
    JSON rewrite after each.  ``tick(env_steps, act)`` is called after every env step (SB3) or
    vector step (skrl): it evaluates when one is due and says whether the budget is left."""

    def __init__(self, args, entry: dict, save):
        self.args, self.entry, self.save = args, entry, save
        self.t0, self.paused, self.next_eval = time.perf_counter(), 0.0, args.eval_every_s
        self.env_steps = 0
        entry["curve"] = []

    def train_s(self) -> float:
        return time.perf_counter() - self.t0 - self.paused

    def evaluate(self, env_steps: int, act, episodes: int) -> dict:
        start = time.perf_counter()
        row = {"train_wall_clock_s": round(self.train_s(), 1), "env_steps": int(env_steps), "episodes": episodes,
               **score(act, episodes, self.args.seed)}
        row["eval_s"] = round(time.perf_counter() - start, 1)
        self.paused += time.perf_counter() - start
        return row

    def tick(self, env_steps: int, act) -> bool:
        self.env_steps = env_steps
        t = self.train_s()
        if t >= self.args.budget_s:
            return False
        if t >= self.next_eval:
            row = self.evaluate(env_steps, act, self.args.eval_episodes)
            self.entry["curve"].append(row)
            print(f"  {row['train_wall_clock_s']:7.1f} s  {env_steps:8,} env steps  success {row['success_rate']:.2f} "
                  f"over {row['episodes']} {row['counts']}", flush=True)
            self.next_eval += self.args.eval_every_s
            self.save()
        return True


def sb3_sac(clock: Clock, seed: int):
    """SB3's SAC on ``gymnasium.make("xuav_jax/UavNav-v0")`` (docs/interop.md's block), stopped by
    ``clock``; the deterministic policy (obs (N, F) -> (N, 2))."""
    import gymnasium
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    import xuav_jax.interop.gymnasium  # noqa: F401  (registers xuav_jax/UavNav-v0)

    torch.set_num_threads(1)  # JAX steps the env on the same cores (docs/interop.md)
    env = gymnasium.make("xuav_jax/UavNav-v0")
    model = SAC("MlpPolicy", env, learning_starts=LEARNING_STARTS, policy_kwargs={"net_arch": [256, 256]},
                seed=seed, verbose=0)

    def act(obs):
        return model.predict(obs, deterministic=True)[0]

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return clock.tick(self.num_timesteps, act)

    model.learn(total_timesteps=10**9, callback=Stop())  # the clock ends it
    return act


def skrl_sac(clock: Clock, seed: int, memory_steps: int, num_envs: int = SKRL_NUM_ENVS):
    """skrl's SAC (JAX) on ``gymnasium.make_vec("xuav_jax/UavNav-v0", autoreset_mode="SameStep")``
    with ``skrl_time_limits`` (docs/interop.md's block), stopped by ``clock``; the deterministic policy."""
    import gymnasium
    from skrl import config
    from skrl.agents.jax.base import ExperimentCfg
    from skrl.agents.jax.sac import SAC, SAC_CFG
    from skrl.envs.wrappers.jax import wrap_env
    from skrl.memories.jax import RandomMemory
    from skrl.trainers.jax import SequentialTrainer, SequentialTrainerCfg
    from skrl.utils.model_instantiators.jax import deterministic_model, gaussian_model

    import xuav_jax.interop.gymnasium  # noqa: F401  (registers xuav_jax/UavNav-v0)
    from xuav_jax.interop.trainers import skrl_time_limits

    config.jax.key = seed
    env = wrap_env(gymnasium.make_vec("xuav_jax/UavNav-v0", num_envs=num_envs, autoreset_mode="SameStep"))
    spaces = {"observation_space": env.observation_space, "action_space": env.action_space}
    layers = {"name": "net", "layers": [256, 256], "activations": "relu"}
    models = {"policy": gaussian_model(**spaces, network=[{**layers, "input": "OBSERVATIONS"}], output="tanh(ACTIONS)",
                                       clip_actions=True)}
    for name in ("critic_1", "critic_2", "target_critic_1", "target_critic_2"):
        models[name] = deterministic_model(**spaces, network=[{**layers, "input": "concatenate([OBSERVATIONS, ACTIONS])"}],
                                           output="ONE")
    for model in models.values():
        model.init_state_dict(role="")
    cfg = SAC_CFG(random_timesteps=LEARNING_STARTS // num_envs, learning_starts=LEARNING_STARTS // num_envs,
                  experiment=ExperimentCfg(write_interval=0, checkpoint_interval=0))  # no logs, no checkpoints
    agent = skrl_time_limits(SAC(models=models, memory=RandomMemory(memory_size=memory_steps // num_envs, num_envs=num_envs),
                                 **spaces, cfg=cfg))
    policy = models["policy"]

    def deterministic(params, obs):  # the mean action, tanh(ACTIONS): policy.act's "mean_actions"
        import jax.numpy as jnp

        mean, _ = policy.apply(params, {"observations": obs}, "policy")
        return jnp.clip(mean, -1, 1)

    act = (deterministic, lambda: policy.state_dict.params)

    post = agent.post_interaction

    def post_interaction(*, timestep, timesteps):
        post(timestep=timestep, timesteps=timesteps)
        if not clock.tick((timestep + 1) * num_envs, act):
            raise BudgetSpent

    agent.post_interaction = post_interaction
    trainer = SequentialTrainer(env=env, agents=agent, cfg=SequentialTrainerCfg(timesteps=10**9, headless=True,
                                                                                disable_progressbar=True))
    try:
        trainer.train()
    except BudgetSpent:
        pass
    return act


def straight_baseline() -> dict | None:
    """The fly-straight row of the committed suburban scene in ``results/table.json``."""
    try:
        rows = json.loads(TABLE.read_text())["rows"]
    except (OSError, ValueError, KeyError):
        return None
    row = next((r for r in rows if r.get("label") == "suburban straight"), None)
    return None if row is None else {"success_rate": row["success_rate"], "episodes": row["episodes"],
                                     "seed": row["seed"], "source": "results/table.json, row 'suburban straight'"}


def plot(result: dict, path: Path) -> None:
    """Success on the committed suburban scene against training wall clock, one line per trainer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, entry in result["results"].items():
        curve = entry.get("curve") or []
        if curve:
            line, = ax.plot([r["train_wall_clock_s"] / 60 for r in curve], [100 * r["success_rate"] for r in curve],
                            "o-", label=f"{name} ({curve[0]['episodes']} episodes a point)")
            if "final" in entry:
                f = entry["final"]
                ax.plot([f["train_wall_clock_s"] / 60], [100 * f["success_rate"]], "*", ms=12, color=line.get_color(),
                        label=f"{name} final ({f['episodes']} episodes)")
    base = result.get("straight_baseline")
    if base:
        ax.axhline(100 * base["success_rate"], ls="--", color="gray", label="fly straight (results/table.json)")
    ax.set_xlabel("training wall clock, minutes (evaluations excluded)")
    ax.set_ylabel("success on the committed suburban scene, %")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("SB3 SAC and skrl SAC on xuav_jax/UavNav-v0, one CPU core", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


LABELS = {"sb3_sac": "SB3 SAC, single env", "skrl_sac": "skrl SAC (JAX), 8 envs + `skrl_time_limits`"}


def markdown(result: dict) -> str:
    """docs/interop.md's table of ``result`` (a test checks the page holds it as written)."""
    lines = ["| trainer | env steps in its budget | success during training | final policy |",
             "|---|---|---|---|"]
    for name in TRAINERS:
        entry = result["results"].get(name)
        if not entry or not entry.get("complete"):
            continue
        curve, f = entry["curve"], entry["final"]
        during = ", ".join(f"{100 * r['success_rate']:.0f}% at {r['train_wall_clock_s'] / 60:.3g} min" for r in curve)
        during += f" ({entry['eval_episodes']} episodes each)"
        counts = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in f["counts"].items() if v)
        lines.append(f"| {LABELS[name]} | {entry['env_steps']:,} in {entry['train_wall_clock_s']:.0f} s | {during} | "
                     f"**{100 * f['success_rate']:.0f}%** of {f['episodes']} ({counts}) |")
    return "\n".join(lines) + "\n"


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("torch", "stable-baselines3", "skrl", "gymnasium", "jax", "flax", "optax"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def parser() -> cli.OneLineParser:
    p = cli.OneLineParser(prog="python -m experiments.interop_trainers", description=__doc__.split("\n\n")[0])
    p.add_argument("--trainers", default=",".join(TRAINERS), help=f"comma-separated, of {','.join(TRAINERS)} (default both, in turn)")
    p.add_argument("--budget-s", type=cli.number(0.0, "--budget-s", inclusive=False), default=900.0,
                   help="training wall clock of each trainer, env build and compilation included, evaluations excluded (default 900)")
    p.add_argument("--eval-every-s", type=cli.number(0.0, "--eval-every-s", inclusive=False), default=150.0,
                   help="training seconds between evaluations (default 150)")
    p.add_argument("--eval-episodes", type=cli.positive, default=30, help="committed-scene episodes per evaluation (default 30)")
    p.add_argument("--episodes", type=cli.positive, default=100, help="committed-scene episodes of the final policy (default 100)")
    p.add_argument("--skrl-memory", type=cli.integer(LEARNING_STARTS, None, "--skrl-memory"), default=100_000,
                   help="skrl's replay size in env steps (default 100,000: skrl's JAX memory copies the whole buffer "
                        "on every add, 95 ms for a 1M x 29 tensor on this CPU, 6 ms at 100k)")
    p.add_argument("--seed", type=int, default=0, help="training seed and evaluation seed (default 0)")
    p.add_argument("--out", default=None, help="result JSON (default experiments/results/interop_trainers.json; "
                                               "with --smoke, one in the temp folder)")
    p.add_argument("--plot", default=None, help="plot path (default beside --out, .png)")
    p.add_argument("--smoke", action="store_true", help=f"a toy size (defaults {SMOKE}): a test that the script runs, not a result")
    p.add_argument("--note", default="", help="a note stored in the JSON (e.g. that the machine was shared)")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = parser()
    if "--smoke" in argv:  # the toy size, under any value given on the command line
        p.set_defaults(**SMOKE)
    args = p.parse_args(argv)
    trainers = [t for t in args.trainers.split(",") if t]
    if not trainers or any(t not in TRAINERS for t in trainers):
        p.error(f"--trainers takes a subset of {','.join(TRAINERS)}, got {args.trainers!r}")
    out = Path(args.out) if args.out else (Path(tempfile.gettempdir()) / "interop_trainers_smoke.json" if args.smoke
                                           else RESULTS / "interop_trainers.json")
    plot_path = Path(args.plot) if args.plot else out.with_suffix(".png")
    from xuav_jax.files import portable_command
    from xuav_jax.machine import fingerprint

    previous = {}
    if out.exists():  # the other trainer's entry, from its own run
        try:
            old = json.loads(out.read_text())
            if old.get("script") == "experiments.interop_trainers" and bool(old.get("smoke")) == args.smoke:
                previous = old.get("results", {})
        except ValueError:
            pass
    result = {"script": "experiments.interop_trainers", "smoke": args.smoke,
              "clock": "training wall clock: env build and compilation included, evaluations excluded",
              "score": "deterministic policy, our evaluator (xuav_jax.sim.rollout.run_episodes) on the committed suburban scene",
              "straight_baseline": straight_baseline(), "results": {k: v for k, v in previous.items() if k not in trainers}}
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        out.write_text(json.dumps(result, indent=2) + "\n")
        plot(result, plot_path)

    for name in trainers:
        entry = {"command": portable_command("experiments.interop_trainers", argv), "machine": fingerprint(),
                 "versions": versions(), "load_average_start": [round(x, 2) for x in os.getloadavg()], "note": args.note,
                 "budget_s": args.budget_s, "eval_every_s": args.eval_every_s, "eval_episodes": args.eval_episodes,
                 "seed": args.seed, "learning_starts": LEARNING_STARTS, "complete": False}
        if name == "skrl_sac":
            entry.update(num_envs=SKRL_NUM_ENVS, memory_env_steps=args.skrl_memory)
        result["results"][name] = entry
        print(f"{name}: {args.budget_s:.0f} s of training", flush=True)
        clock = Clock(args, entry, save)
        try:
            act = sb3_sac(clock, args.seed) if name == "sb3_sac" else skrl_sac(clock, args.seed, args.skrl_memory)
        except ModuleNotFoundError as e:
            result["results"][name] = {"skipped": f"not installed: {e.name}"}
            print(f"{name}: skipped ({e.name} is not installed)", flush=True)
            save()
            continue
        entry["train_wall_clock_s"], entry["env_steps"] = round(clock.train_s(), 1), clock.env_steps
        entry["final"] = clock.evaluate(clock.env_steps, act, args.episodes)
        entry["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
        entry["complete"] = True
        f = entry["final"]
        print(f"{name}: {clock.env_steps:,} env steps in {entry['train_wall_clock_s']:.0f} s; final policy's committed "
              f"suburban success {f['success_rate']:.2f} over {f['episodes']} episodes {f['counts']}", flush=True)
        save()
    print(markdown(result), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
