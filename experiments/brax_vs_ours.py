"""Brax's PPO, Brax's SAC and ours on the same env, one after another, the same wall clock each.

    python -m experiments.brax_vs_ours                      # 480 s each on this CPU (about 30 min in all)
    python -m experiments.brax_vs_ours --budget-s 900 --out experiments/results/brax_vs_ours_gpu.json

Each learner trains on the env of our cpu recipe (``xuav_jax.config.PRESETS["cpu"].env``: nine
suburban layouts, a fifth of the starts near the goal) for ``--budget-s`` seconds of wall clock,
compilation included, in this one process:

* **Brax PPO** (``brax.training.agents.ppo``) with MuJoCo Playground's PPO settings for the DM
  Control suite (``mujoco_playground/config/dm_control_suite_params.py``, ``brax_ppo_config``:
  reward scaling 10, observation normalisation, unroll 30, 32 minibatches, 16 updates per batch,
  discount 0.995, learning rate 1e-3, entropy 1e-2, env resets after every training step), its
  2,048 envs and batch 1,024 divided by 16 (128 envs, batch 64) so that one training step is
  61,440 env steps instead of 983,040; fixed before any run, as a CPU size.
* **Brax SAC** (``brax.training.agents.sac``) with Playground's SAC settings from the same file
  (``brax_sac_config``: 128 envs, batch 512, 8 updates per step, learning rate 1e-3, LayerNorm
  critics, observation normalisation, 4M replay, 8,192 prefill).
* **ours**: ``xuav_jax.sac.run.Run(--runs-dir, "ours-<date>-<time>").train`` (the front door
  ``make train`` uses: its checks, lock and run folder) with ``PRESETS["cpu"]`` and
  ``train.time_budget_s = --budget-s`` (its 720k-step budget still ends it if reached first).

Both Brax trainers run through the env's named stack, as a Brax user is told to
(``wrap_env_fn=xuav_jax.sim.wrappers.wrap_for_brax_training``: vmap, Brax's episode bookkeeping
with the env's 500-step time limit kept as a truncation, so they bootstrap at a time-out, and
fresh episodes at every reset, as ours); no patch is called here.
Brax has no wall-clock stop, so the script asks for far more steps than fit and stops the
trainer at the first of its evaluations that ends past the budget (hooking
``brax.training.acting.Evaluator``, which also hands over the policy parameters of every
evaluation); Brax's evaluations are its own (deterministic, 128 episodes of the training env
under the same stack).
Ours are its evaluations during the run (deterministic, 300 episodes on validation layouts
4-6).  Every learner's final policy (Brax: the last evaluated parameters, through Brax's own
``make_inference_fn`` with ``deterministic=True``; ours: the policy its run ships) and every
Brax evaluation's parameters are then scored, outside the budget, by our evaluator on the
committed suburban scene (Table I's row: 100 episodes, seed 0).  Nothing here is tuned: the
settings are fixed above; ``--ppo-resets-per-eval`` and ``--sac-eval-every`` only space Brax's
evaluations (points on the curve) for the budget.  Writes the JSON after each learner (a partial
run keeps what it measured) and a plot of success against wall clock.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path

from xuav_jax import cli

RESULTS = Path(__file__).resolve().parent / "results"
LEARNERS = ("brax_ppo", "brax_sac", "ours")
PLAYGROUND = "mujoco_playground/config/dm_control_suite_params.py"
CPU_SCALE = 16
"""Playground's PPO num_envs and batch_size are divided by this on the CPU (2,048 -> 128, 1,024 -> 64)"""

BRAX_PPO = dict(  # brax_ppo_config (Playground), num_envs and batch_size / CPU_SCALE
    reward_scaling=10.0, normalize_observations=True, action_repeat=1, unroll_length=30, num_minibatches=32,
    num_updates_per_batch=16, discounting=0.995, learning_rate=1e-3, entropy_cost=1e-2,
    num_envs=2048 // CPU_SCALE, batch_size=1024 // CPU_SCALE,
)
BRAX_SAC = dict(  # brax_sac_config (Playground), network_factory q_network_layer_norm=True
    reward_scaling=1.0, normalize_observations=True, action_repeat=1, discounting=0.99,
    learning_rate=1e-3, num_envs=128, batch_size=512, grad_updates_per_step=8,
    max_replay_size=1048576 * 4, min_replay_size=8192,
)
NUM_EVAL_ENVS = 128  # Brax's (and Playground's) default
SMOKE = {  # --smoke: every trainer at a toy size, to test that the script runs (not a result)
    "brax_ppo": dict(num_envs=8, batch_size=8, num_minibatches=2, unroll_length=5, num_updates_per_batch=1),
    "brax_sac": dict(num_envs=8, batch_size=32, grad_updates_per_step=1, min_replay_size=64, max_replay_size=4096),
    "num_eval_envs": 4,
}


class BudgetSpent(Exception):
    """Raised from Brax's progress_fn once the wall-clock budget is spent: it stops the trainer."""


@contextlib.contextmanager
def brax_watch(budget_s: float, label: str, num_eval_envs: int):
    """Record every Brax evaluation (wall clock, policy parameters, Brax's inference factory;
    ``record["progress_fn"]``, the trainer's progress_fn, adds the env steps) and stop the trainer
    at the first that ends past ``budget_s`` (never at the one before training: every run trains
    at least one epoch).  Yields the record: ``points`` (one per evaluation) and ``make_policy``."""
    import jax
    from brax.training import acting

    record = {"points": [], "make_policy": None, "t0": time.perf_counter()}
    init, run = acting.Evaluator.__init__, acting.Evaluator.run_evaluation

    def hooked_init(self, eval_env, eval_policy_fn, *args, **kw):
        record["make_policy"] = eval_policy_fn  # Brax's make_inference_fn(networks), deterministic_eval bound
        init(self, eval_env, eval_policy_fn, *args, **kw)

    def hooked_run(self, policy_params, *args, **kw):
        metrics = run(self, policy_params, *args, **kw)
        wall = time.perf_counter() - record["t0"]
        record["points"].append({"wall_clock_s": round(wall, 2), "params": jax.device_get(policy_params),
                                 "success_rate": float(metrics.get("eval/episode_success", float("nan"))),
                                 "mean_return": float(metrics.get("eval/episode_reward", float("nan")))})
        return metrics

    def progress(step, _metrics):  # called by both trainers right after each evaluation
        p = record["points"][-1]
        p["env_steps"] = int(step)
        print(f"  {label}: {p['wall_clock_s']:.0f}s, {step:,} env steps, success {p['success_rate']:.3f} "
              f"(Brax eval, {num_eval_envs} episodes)", flush=True)
        if p["wall_clock_s"] >= budget_s and len(record["points"]) > 1:
            raise BudgetSpent

    record["progress_fn"] = progress
    acting.Evaluator.__init__, acting.Evaluator.run_evaluation = hooked_init, hooked_run
    try:
        yield record
    finally:
        acting.Evaluator.__init__, acting.Evaluator.run_evaluation = init, run


def run_brax(kind: str, env, budget_s: float, eval_every: int, seed: int, settings: dict, num_eval_envs: int) -> dict:
    """Train Brax ``kind`` (``ppo`` or ``sac``) on ``env`` until the budget is spent; its curve and last parameters."""
    from xuav_jax.sim.wrappers import wrap_for_brax_training

    evals = 10_000  # far more than fit: the budget stops the trainer
    with brax_watch(budget_s, f"brax {kind}", num_eval_envs) as record:
        common = dict(environment=env, episode_length=env.config.max_steps, num_eval_envs=num_eval_envs,
                      deterministic_eval=True, seed=seed, progress_fn=record["progress_fn"],
                      wrap_env_fn=wrap_for_brax_training)
        try:
            if kind == "ppo":
                from brax.training.agents.ppo import train as ppo

                per_step = settings["batch_size"] * settings["num_minibatches"] * settings["unroll_length"]
                # Playground resets the envs after every training step (num_timesteps / (num_evals-1) /
                # num_resets_per_eval / 983,040 = 0.68 -> 1 step per reset); here too, an evaluation every
                # ``eval_every`` training steps (= resets)
                ppo.train(num_timesteps=per_step * eval_every * (evals - 1), num_evals=evals, num_resets_per_eval=eval_every,
                          **common, **settings)
            else:
                import functools

                from brax.training.agents.sac import networks as sac_networks
                from brax.training.agents.sac import train as sac

                make_networks = functools.partial(sac_networks.make_sac_networks, q_network_layer_norm=True)
                prefill = -(-settings["min_replay_size"] // settings["num_envs"]) * settings["num_envs"]
                sac.train(num_timesteps=prefill + eval_every * (evals - 1), num_evals=evals, network_factory=make_networks,
                          **common, **settings)
            stopped = "finished its steps"
        except BudgetSpent:
            stopped = "budget"
    points = record["points"]
    return {"points": points, "make_policy": record["make_policy"], "stopped_by": stopped,
            "wall_clock_s": points[-1]["wall_clock_s"] if points else None}


def score_brax(record: dict, env, episodes: int, seed: int) -> None:
    """Each evaluation's parameters on the committed scene (our evaluator, deterministic): ``committed_success_rate``."""
    import jax

    from xuav_jax.sim.rollout import run_episodes
    from xuav_jax.sim.env import SUCCESS

    make_policy, key = record["make_policy"], jax.random.PRNGKey(0)  # deterministic: the key is unused

    def act(params, obs):
        return make_policy(params, deterministic=True)(obs, key)[0]

    for p in record["points"]:
        out = run_episodes(env, act, episodes, seed=seed, params=p["params"])
        p["committed_success_rate"] = float((out["outcome"] == SUCCESS).mean())


def run_ours(config, budget_s: float, runs_dir: Path) -> dict:
    """Our trainer (:meth:`xuav_jax.sac.run.Run.train`, as ``make train``) with ``config`` and the
    wall-clock budget, in a new run folder under ``runs_dir``; its result."""
    from xuav_jax import tree
    from xuav_jax.sac.run import Run

    config = tree.replace(config, "train.time_budget_s", float(budget_s))
    run = Run(runs_dir, f"ours-{time.strftime('%Y%m%d-%H%M%S')}")

    def progress(rows, points):
        if points:
            p = points[0]
            print(f"  ours: {p['wall_clock_s']:.0f}s, {p['env_steps']} steps, success {p['success_rate']:.3f} "
                  f"({config.train.eval_during_episodes} validation episodes)", flush=True)

    t0 = time.perf_counter()
    result = run.train(config, env_name=config.env.scene, resume="never", progress_fn=progress,
                       command="experiments.brax_vs_ours (in-process Run.train)")
    result["outer_wall_clock_s"] = round(time.perf_counter() - t0, 2)
    return result


def first_reaching(points: list[dict], key: str, level: float):
    """Wall clock of the first point whose ``key`` is at least ``level`` (None if none)."""
    return next((p["wall_clock_s"] for p in points if p.get(key) is not None and p[key] >= level), None)


def summarise(points: list[dict], key: str) -> dict:
    return {f"first_{int(100 * lv)}pct_s": first_reaching(points, key, lv) for lv in (0.5, 0.9)}


def build_parser() -> argparse.ArgumentParser:
    p = cli.OneLineParser(prog="python -m experiments.brax_vs_ours", description=__doc__.split("\n\n")[0])
    p.add_argument("--budget-s", type=cli.number(0.0, "--budget-s", inclusive=False), default=480.0, help="wall clock of each learner, compilation included (default 480: this 2-core CPU)")
    p.add_argument("--learners", default=",".join(LEARNERS), help=f"comma-separated, in this order: {','.join(LEARNERS)}")
    p.add_argument("--ppo-resets-per-eval", type=cli.positive, default=1,
                   help="Brax PPO training steps (61,440 env steps each) between its evaluations (default 1)")
    p.add_argument("--sac-eval-every", type=cli.positive, default=51_200, help="Brax SAC env steps between its evaluations (default 51,200)")
    p.add_argument("--preset", default="cpu", help="our preset (its env is every learner's; default cpu)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="a config field of our preset (tests shrink the env with it); repeatable")
    p.add_argument("--episodes", type=cli.positive, default=100, help="committed-scene episodes per score (default 100)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every learner and the evaluation seed (default 0)")
    p.add_argument("--runs-dir", default="runs/brax_vs_ours", help="where our run's folder goes (default runs/brax_vs_ours)")
    p.add_argument("--out", default=str(RESULTS / "brax_vs_ours_cpu.json"), help="result JSON path")
    p.add_argument("--plot", default=None, help="plot path (default beside --out, .png)")
    p.add_argument("--smoke", action="store_true", help="Brax's trainers at a toy size (a test that the script runs; not a result)")
    p.add_argument("--note", default="", help="a note stored in the JSON (e.g. that the machine was shared)")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    learners = [x for x in args.learners.split(",") if x]
    if not learners or any(x not in LEARNERS for x in learners):
        parser.error(f"--learners takes a comma-separated subset of {','.join(LEARNERS)}, got {args.learners!r}")
    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        print(f"error: --out {out}: its folder does not exist", file=sys.stderr)
        return 2
    from xuav_jax import config as cfg
    from xuav_jax import tree
    from xuav_jax.files import portable_command
    from xuav_jax.machine import fingerprint
    from xuav_jax.sim.env import EnvConfig, make_env

    try:
        config = cfg.preset(args.preset)
        config = tree.apply(config, args.overrides)
        tree.validate(config)
    except tree.ConfigError as e:
        parser.error(str(e))
    config = tree.replace(config, "train.seed", args.seed)
    brax = {"brax_ppo": dict(BRAX_PPO), "brax_sac": dict(BRAX_SAC)}
    num_eval_envs = NUM_EVAL_ENVS
    if args.smoke:
        for k in brax:
            brax[k].update(SMOKE[k])
        num_eval_envs = SMOKE["num_eval_envs"]
    committed_config = EnvConfig(scene=config.env.scene, max_steps=config.env.max_steps)
    result = {
        "command": portable_command("experiments.brax_vs_ours", argv),
        "machine": fingerprint(), "load_average_start": list(os.getloadavg()), "note": args.note,
        "budget_s_per_learner": args.budget_s, "smoke": args.smoke, "learners": learners, "seed": args.seed,
        "train_env": tree.to_dict(config.env),
        "score": {"env": "committed " + config.env.scene + " (Table I's row)", "episodes": args.episodes, "seed": args.seed,
                  "policy": "deterministic", "by": "xuav_jax.sim.rollout.run_episodes"},
        "settings": {
            "brax_ppo": {**brax["brax_ppo"], "num_resets_per_eval": args.ppo_resets_per_eval, "num_eval_envs": num_eval_envs,
                         "source": PLAYGROUND + ": brax_ppo_config, num_envs 2048 and batch_size 1024 divided by "
                         f"{CPU_SCALE} for the CPU; network: Brax's default make_ppo_networks",
                         "wrap_env_fn": "xuav_jax.sim.wrappers.wrap_for_brax_training (fresh resets, time-outs as truncations)"},
            "brax_sac": {**brax["brax_sac"], "q_network_layer_norm": True, "eval_every_env_steps": args.sac_eval_every,
                         "num_eval_envs": num_eval_envs, "source": PLAYGROUND + ": brax_sac_config (num_resets_per_eval=10 "
                         "is not an argument of the pinned brax's SAC)",
                         "wrap_env_fn": "xuav_jax.sim.wrappers.wrap_for_brax_training (fresh resets, time-outs as truncations)"},
            "ours": {"preset": args.preset, "time_budget_s": args.budget_s, "overrides": args.overrides},
        },
        "results": {},
    }
    env = make_env(config.env)
    committed = make_env(committed_config)
    plot_path = Path(args.plot) if args.plot else out.with_suffix(".png")
    for learner in learners:
        print(f"{learner}: training for {args.budget_s:.0f} s", flush=True)
        load = list(os.getloadavg())
        if learner == "ours":
            r = run_ours(config, args.budget_s, Path(args.runs_dir))
            from xuav_jax.flight import policy as policies
            from xuav_jax.sim.env import SUCCESS
            from xuav_jax.sim.rollout import run_episodes

            fn, desc = policies.load("sac", str(Path(r["run_dir"]) / "policy.msgpack"))
            final = run_episodes(committed, fn, args.episodes, seed=args.seed)
            curve = [{"env_steps": s, "wall_clock_s": w, "success_rate": v}
                     for s, w, v in zip(*(r["eval_curve"][k] for k in ("env_steps", "wall_clock_s", "success_rate")))]
            entry = {"wall_clock_s": r["wall_clock_s"], "outer_wall_clock_s": r["outer_wall_clock_s"], "env_steps": r["env_steps"],
                     "curve": curve, "curve_is": f"its evaluations during the run: deterministic, {config.train.eval_during_episodes} "
                     f"episodes on {r['selection_env']}",
                     "policy": f"the shipped one (best evaluated, at {r['policy_env_steps']} env steps)", "run_dir": r["run_dir"],
                     "final_committed_success_rate": float((final["outcome"] == SUCCESS).mean()),
                     "final_success_rate_run": r["final_success_rate"]}
        else:
            kind = learner.split("_")[1]
            every = args.ppo_resets_per_eval if kind == "ppo" else args.sac_eval_every
            r = run_brax(kind, env, args.budget_s, every, args.seed, brax[learner], num_eval_envs)
            t_score = time.perf_counter()
            score_brax(r, committed, args.episodes, args.seed)
            curve = [{k: v for k, v in p.items() if k != "params"} for p in r["points"]]
            entry = {"wall_clock_s": r["wall_clock_s"], "env_steps": curve[-1]["env_steps"] if curve else 0, "stopped_by": r["stopped_by"],
                     "curve": curve, "curve_is": f"Brax's evaluations: deterministic, {num_eval_envs} episodes of the training env "
                     "under Brax's wrappers; committed_success_rate: the same parameters on the committed scene (our evaluator)",
                     "policy": "the last evaluated parameters, make_inference_fn(deterministic=True)",
                     "final_committed_success_rate": curve[-1]["committed_success_rate"] if curve else None,
                     "scoring_s": round(time.perf_counter() - t_score, 1)}
        entry["load_average_before"] = load
        entry["load_average_after"] = list(os.getloadavg())
        entry["env_steps_per_s"] = round(entry["env_steps"] / entry["wall_clock_s"], 1) if entry["wall_clock_s"] else None
        entry.update(summarise(curve, "success_rate"))
        if learner != "ours":
            entry.update({f"committed_{k}": v for k, v in summarise(curve, "committed_success_rate").items()})
        best = max((p["success_rate"] for p in curve), default=0.0)
        entry["learned"] = bool(entry["final_committed_success_rate"] and entry["final_committed_success_rate"] >= 0.5 or best >= 0.5)
        result["results"][learner] = entry
        result["complete"] = len(result["results"]) == len(learners)
        out.write_text(json.dumps(result, indent=2) + "\n")
        _plot(result, plot_path)
        print(f"{learner}: {entry['env_steps']:,} env steps in {entry['wall_clock_s']:.0f} s; committed-scene success "
              f"{entry['final_committed_success_rate']:.2f} ({args.episodes} episodes); wrote {out}", flush=True)
    result["load_average_end"] = list(os.getloadavg())
    result["did_not_learn"] = [k for k, v in result["results"].items() if not v["learned"]]
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"did not learn (under 50% at every point and at the end): {', '.join(result['did_not_learn']) or 'none'}; "
          f"wrote {out} and {plot_path}", flush=True)
    return 0


LABELS = {"brax_ppo": "Brax PPO (Playground defaults, /16 envs)", "brax_sac": "Brax SAC (Playground defaults)",
          "ours": "xuav_jax SAC (cpu preset)"}


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for i, (name, r) in enumerate(result["results"].items()):
        c = f"C{i}"
        pts = r["curve"]
        ax.plot([p["wall_clock_s"] for p in pts], [p["success_rate"] for p in pts], "o-", color=c,
                label=LABELS[name] + (": its own evaluations" if name != "ours" else ": validation evaluations"))
        if name != "ours":
            ax.plot([p["wall_clock_s"] for p in pts], [p["committed_success_rate"] for p in pts], "x:", color=c,
                    label=LABELS[name].split(" (")[0] + ": same parameters, committed scene")
        if r["final_committed_success_rate"] is not None and r["wall_clock_s"]:
            ax.plot([r["wall_clock_s"]], [r["final_committed_success_rate"]], "*", color=c, ms=14)
    ax.axhline(0.95, color="k", lw=0.8, ls="--")
    ax.set_xlabel("wall clock of the learner (s, compilation included)")
    ax.set_ylabel("deterministic success rate")
    ax.set_ylim(-0.02, 1.02)
    m = result["machine"]
    ax.set_title(f"suburban, {result['budget_s_per_learner']:.0f} s each, {m.get('cpu_model') or m.get('device', '')}"[:90], fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3)
    fig.text(0.99, 0.01, "star: final policy, committed suburban scene, 100 episodes (our evaluator)", ha="right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    from xuav_jax.machine import pin_cpu_numerics

    pin_cpu_numerics()  # as make train: every learner runs under the same XLA:CPU flags
    sys.exit(main())
