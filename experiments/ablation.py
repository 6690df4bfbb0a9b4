"""Which of the literature's tricks for parallel off-policy RL help our SAC (issue 3).

``python -m experiments.ablation [--preset cpu] [--budget-s 480] [--variants base,no_layer_norm,...] [--generalisation suburban:1,urban]``
trains the preset once as it is (``base``) and once per variant that changes one setting:
LayerNorm in the critics, observation normalisation, batch size, updates per env step (and
two that combine the CPU winners, on one layout and on nine).  Every
run gets the same wall-clock budget, seed and evaluation schedule (deterministic policy on
fresh episodes every ``--eval-every-steps``), then the final 100-episode evaluation of its best
policy.  Runs are subprocesses of ``python -m xuav_jax.train``; a variant whose
``result.json`` already exists under ``--runs-dir`` is read, not rerun, so a killed sweep
continues where it stopped.  ``--generalisation`` also scores each run's policy on layouts
it never trained on.  Writes ``experiments/results/ablation_<preset>.json`` (each
run's command, curve, evaluations and final success) and a plot of evaluated success
against wall clock and against env steps.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"

# name -> (what it tests, extra train flags).  ``base`` is the preset unchanged.
VARIANTS: dict[str, tuple[str, list[str]]] = {
    "base": ("the preset as shipped", []),
    "no_layer_norm": ("critics without LayerNorm", ["--no-critic-layer-norm"]),
    "no_obs_norm": ("no observation normalisation", ["--no-normalize-observations"]),
    "batch_x4": ("4x the batch size", ["--batch-size", "x4"]),
    "utd_half": ("half the updates per env step", ["--updates-per-iteration", "half"]),
    "utd_double": ("twice the updates per env step", ["--updates-per-iteration", "x2"]),
    "utd_half_no_ln": ("the two CPU winners together: half the updates, no LayerNorm",
                       ["--updates-per-iteration", "half", "--no-critic-layer-norm"]),
    "utd_half_no_ln_layouts9": ("the same on 9 suburban layouts (committed + 8 generated)",
                                ["--updates-per-iteration", "half", "--no-critic-layer-norm", "--layouts", "9"]),
}


# What ``base`` is: the preset with these settings.  For the cpu preset they are the settings
# it had before this sweep changed it (4 updates per iteration, LayerNorm critics, one layout),
# so that a rerun measures the same comparison.
BASE_FLAGS: dict[str, list[str]] = {
    "cpu": ["--updates-per-iteration", "4", "--critic-layer-norm", "--layouts", "1"],
}


def _flags(name: str, preset_name: str, preset) -> list[str]:
    """``BASE_FLAGS`` then the variant's flags, relative values ("x4", "half") resolved against base."""
    fixed = BASE_FLAGS.get(preset_name, [])
    base = {"--batch-size": preset.sac.batch_size, "--updates-per-iteration": preset.train.updates_per_iteration}
    base.update({f: int(v) for f, v in zip(fixed, fixed[1:]) if f in base})
    out, flags = list(fixed), VARIANTS[name][1]
    for i, f in enumerate(flags):
        prev = flags[i - 1] if i else None
        if f in ("x2", "x4", "half"):
            v = base[prev]
            f = str(max(1, v * 2 if f == "x2" else v * 4 if f == "x4" else v // 2))
        out.append(f)
    return out


def _scene_spec(text: str) -> tuple[str, int | None]:
    kind, _, seed = text.partition(":")
    if kind not in ("suburban", "urban") or (seed and not seed.isdigit()):
        raise ValueError(f"bad --generalisation entry {text!r}: use kind[:seed], kind suburban or urban")
    return kind, int(seed) if seed else None


def _generalisation(run_dir: Path, scenes) -> dict[str, float]:
    """Success of the run's shipped policy on each layout (100 deterministic episodes, seed 0)."""
    from xuav_jax.flight.table import evaluate
    from xuav_jax.sim.env import EnvConfig

    cache = run_dir / "generalisation.json"
    done = json.loads(cache.read_text()) if cache.exists() else {}
    for kind, seed in scenes:
        key = kind if seed is None else f"{kind}:{seed}"
        if key not in done:
            row = evaluate(EnvConfig(scene=kind, scene_seed=seed), 100, 0, "sac", str(run_dir / "policy.msgpack"),
                           run_dir / "eval" / key.replace(":", "_"), quiet=True, plot=False)
            done[key] = row["success_rate"]
            cache.write_text(json.dumps(done, indent=2) + "\n")
    return {k: done[k] for k in (s if d is None else f"{s}:{d}" for s, d in scenes)}


def _plot(runs: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for r in runs:
        ev = r["eval_curve"]
        label = f"{r['variant']} (final {100 * (r['final_success_rate'] or 0):.0f}%)"
        axes[0].plot([t / 60 for t in ev["wall_clock_s"]], ev["success_rate"], marker="o", label=label)
        axes[1].plot([s / 1e3 for s in ev["env_steps"]], ev["success_rate"], marker="o", label=label)
    axes[0].set_xlabel("wall clock (min, compile included)")
    axes[1].set_xlabel("env steps (thousands)")
    axes[0].set_ylabel("evaluated success rate")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1.02)
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.ablation", description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="cpu", help="training preset the variants change (cpu, gpu)")
    p.add_argument("--budget-s", type=float, default=480.0, help="wall-clock training budget of every run")
    p.add_argument("--eval-every-steps", type=int, default=100_000, help="env steps between evaluations in each run")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, from: {', '.join(VARIANTS)}")
    p.add_argument("--runs-dir", default="runs/ablation", help="run folders (a finished run is not rerun)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every run")
    p.add_argument("--out", default=None, help="result JSON (default experiments/results/ablation_<preset>.json)")
    p.add_argument("--generalisation", default="", metavar="SCENES",
                   help="also score each run's policy on these layouts, e.g. 'suburban:1,suburban:2,urban' "
                        "(kind[:scene seed], 100 episodes each, cached in the run folder)")
    args = p.parse_args(argv)
    names = [v for v in args.variants.split(",") if v]
    bad = [v for v in names if v not in VARIANTS]
    if bad or not names:
        p.error(f"unknown variant(s) {', '.join(bad) or '(none)'}; choose from: {', '.join(VARIANTS)}")
    if args.budget_s <= 0 or args.eval_every_steps <= 0:
        p.error("--budget-s and --eval-every-steps must be > 0")
    from xuav_jax.config import ConfigError
    from xuav_jax.config import preset as get_preset

    try:
        preset = get_preset(args.preset)
    except ConfigError as e:
        p.error(str(e))
    try:
        scenes = [_scene_spec(x) for x in args.generalisation.split(",") if x]
    except ValueError as e:
        p.error(str(e))
    out = Path(args.out or RESULTS / f"ablation_{args.preset}.json")
    runs_dir = Path(args.runs_dir) / args.preset
    runs = []
    for name in names:
        result_path = runs_dir / name / "result.json"
        cmd = [sys.executable, "-m", "xuav_jax.train", "--preset", args.preset, "--name", name,
               "--runs-dir", str(runs_dir), "--seed", str(args.seed), "--time-budget-s", str(args.budget_s),
               "--eval-every-steps", str(args.eval_every_steps), "--total-env-steps", str(10**12),
               *_flags(name, args.preset, preset)]
        if not result_path.exists():
            print(f"[{name}] {VARIANTS[name][0]}: {' '.join(cmd[1:])}", flush=True)
            if (runs_dir / name).exists():  # killed mid-run: start that variant afresh
                import shutil

                shutil.rmtree(runs_dir / name)
            t = time.perf_counter()
            rc = subprocess.call(cmd)
            if rc != 0:
                print(f"[{name}] training exited with status {rc}; stopping the sweep", file=sys.stderr)
                return 1
            print(f"[{name}] done in {time.perf_counter() - t:.0f} s", flush=True)
        r = json.loads(result_path.read_text())
        runs.append({
            "variant": name, "tests": VARIANTS[name][0],
            "command": r["commands"][0], "config": r["config"],  # as run (the preset of that day)
            "final_success_rate": r["final_success_rate"], "policy_env_steps": r["policy_env_steps"],
            "env_steps": r["env_steps"], "updates": r["updates"], "wall_clock_s": r["wall_clock_s"],
            "env_steps_per_s": round(r["env_steps"] / max(r["wall_clock_s"], 1e-9), 1),
            "best_eval_success": max(r["eval_curve"]["success_rate"], default=None),
            "eval_curve": r["eval_curve"], "device": r["device"],
        })
        if scenes:
            runs[-1]["generalisation"] = _generalisation(runs_dir / name, scenes)
        elif (runs_dir / name / "generalisation.json").exists():  # scored by an earlier call
            runs[-1]["generalisation"] = json.loads((runs_dir / name / "generalisation.json").read_text())
        print(f"[{name}] final {r['final_success_rate']}, best eval {runs[-1]['best_eval_success']}, "
              f"{runs[-1]['env_steps_per_s']} env-steps/s {runs[-1].get('generalisation', '')}", flush=True)
    result = {"command": portable_command("experiments.ablation", sys.argv[1:] if argv is None else argv),
              "preset": args.preset, "budget_s": args.budget_s, "seed": args.seed, "runs": runs}
    out.write_text(json.dumps(result, indent=2) + "\n")
    _plot(runs, out.with_suffix(".png"), f"ablation on the {args.preset} preset, {args.budget_s:.0f} s each, seed {args.seed}")
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
