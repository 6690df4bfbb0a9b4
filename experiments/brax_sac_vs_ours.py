"""Brax's own SAC on our environment, side by side with ours, for the same wall-clock budget.

``python -m experiments.brax_sac_vs_ours --ours runs/<gpu run>/result.json [--budget-s 300]``
trains ``brax.training.agents.sac`` on the suburban env through its ``brax.envs.base.Env``
interface with MuJoCo Playground's tuned SAC settings for parallel envs (128 envs, batch 512,
8 updates per step, learning rate 1e-3, LayerNorm critics, observation normalisation).  Our
env resets itself (fresh goal per episode), so Brax's own episode/auto-reset wrappers, which
would restore the first goal forever, are replaced by its VmapWrapper alone.  Brax runs
``num_timesteps`` sized from a short calibration so it fits the budget; its evaluations
(deterministic, 128 episodes) give the success-vs-wall-clock curve, and its final policy is
also scored by our evaluator on 100 fresh episodes.  Writes ``brax_sac_vs_ours.json`` and a
plot of both curves.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"

BRAX_TUNED = dict(  # mujoco_playground/config/dm_control_suite_params.py: brax_sac_config
    reward_scaling=1.0, normalize_observations=True, action_repeat=1, discounting=0.99,
    learning_rate=1e-3, num_envs=128, batch_size=512, grad_updates_per_step=8,
    max_replay_size=1048576 * 4, min_replay_size=8192,
)


def run_brax(env, num_timesteps: int, num_evals: int, seed: int = 0):
    from xuav_jax.sim.wrappers import brax_compat

    brax_compat()
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    curve, t0 = [], time.perf_counter()

    def progress(step, metrics):
        curve.append({"env_steps": int(step), "wall_clock_s": round(time.perf_counter() - t0, 2),
                      "success_rate": float(metrics.get("eval/episode_success", float("nan")))})
        print(f"  brax step {step}: {curve[-1]['wall_clock_s']:.0f}s success {curve[-1]['success_rate']:.2f}", flush=True)

    make_networks = functools.partial(sac_networks.make_sac_networks, q_network_layer_norm=True)
    make_policy, params, _ = sac.train(
        environment=env, num_timesteps=num_timesteps, episode_length=env.config.max_steps,
        num_evals=num_evals, num_eval_envs=128,
        deterministic_eval=True, seed=seed, network_factory=make_networks, progress_fn=progress, **BRAX_TUNED)
    return make_policy, params, curve, time.perf_counter() - t0


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.brax_sac_vs_ours", description=__doc__.split("\n\n")[0])
    p.add_argument("--ours", required=True, help="result.json of our training run (same device, same budget)")
    p.add_argument("--budget-s", type=float, default=None, help="wall-clock budget (default: our run's)")
    p.add_argument("--calibration-steps", type=int, default=400_000, help="Brax steps of the speed calibration run")
    p.add_argument("--out", default=str(RESULTS / "brax_sac_vs_ours.json"), help="result JSON path")
    p.add_argument("--plot", default=None, help="plot path (default beside --out)")
    args = p.parse_args(argv)
    import jax

    from xuav_jax.sim.env import make_env
    from xuav_jax.sim.rollout import success_rate

    ours = json.loads(Path(args.ours).read_text())
    budget = args.budget_s or float(ours["wall_clock_s"])
    env = make_env("suburban")
    # Calibrate Brax's end-to-end speed (compile included) on a short run.
    _, _, _, cal_s = run_brax(env, args.calibration_steps, 2)
    rate = args.calibration_steps / cal_s
    steps = int(max(args.calibration_steps, rate * budget * 0.9))
    print(f"brax calibration: {rate:,.0f} env-steps/s incl. compile; running {steps:,} steps for the {budget:.0f}s budget",
          flush=True)
    make_policy, params, curve, seconds = run_brax(env, steps, 12)
    policy = make_policy(params, deterministic=True)
    key = jax.random.PRNGKey(1234)
    final = success_rate(env, lambda obs: policy(obs, key)[0], 100, jax.random.PRNGKey(7))
    dev = jax.devices()[0]
    result = {
        "command": portable_command("experiments.brax_sac_vs_ours", sys.argv[1:] if argv is None else argv),
        "device": f"{dev.platform}: {dev.device_kind}",
        "budget_s": budget,
        "brax": {"config": BRAX_TUNED, "num_timesteps": steps, "wall_clock_s": seconds,
                 "env_steps_per_s": steps / seconds, "curve": curve,
                 "final_success_rate_100": float(final["success_rate"])},
        "ours": {"wall_clock_s": ours["wall_clock_s"], "env_steps": ours["env_steps"],
                 "env_steps_per_s": ours["env_steps"] / ours["wall_clock_s"],
                 "final_success_rate_100": ours["final_success_rate"], "eval_curve": ours.get("eval_curve"),
                 "config": ours.get("config")},
    }
    out = Path(args.out)
    out.write_text(json.dumps(result, indent=2) + "\n")
    _plot(result, Path(args.plot) if args.plot else out.with_suffix(".png"))
    print(f"brax: {result['brax']['final_success_rate_100']:.2f} success, {result['brax']['env_steps_per_s']:,.0f} steps/s; "
          f"ours: {result['ours']['final_success_rate_100']:.2f}, {result['ours']['env_steps_per_s']:,.0f} steps/s")
    return 0


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    b = result["brax"]["curve"]
    ax.plot([p["wall_clock_s"] for p in b], [p["success_rate"] for p in b], "o-", label="Brax SAC (tuned defaults)")
    o = result["ours"].get("eval_curve") or {}
    if o.get("wall_clock_s"):
        ax.plot(o["wall_clock_s"], o["success_rate"], "s-", label="xuav_jax SAC")
    ax.axhline(0.95, color="k", lw=0.8, ls="--")
    ax.set_xlabel("wall clock (s, compilation included)")
    ax.set_ylabel("deterministic success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"suburban, {result['device']}")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
