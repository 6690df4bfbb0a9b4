"""Which depth-grid size is best? (issue 25 item 3; the paper leaves it open)

    python -m experiments.grid_ablation [--grids 3,5,7,9] [--seeds 0-2] [--preset gpu] [--set ...]

For each grid (R x R cells; ``env.camera.grid_rows`` / ``grid_cols``) and with everything else
the recipe's (``--preset``, plus ``--set`` overrides applied to every size alike, e.g. a smaller
step budget on a CPU):

1. trains the seeds in one program and scores each seed's policy on the eight Table I rows,
   100 episodes each (``python -m xuav_jax.release seeds``; its files under ``<out>_runs/``);
2. flies each seed's policy ``--trust-episodes`` episodes on each committed scene
   (``python -m xuav_jax.eval``) and runs the explanation trust suite on them with the default
   method (``python -m xuav_jax.explain.trust --methods occlusion``): the top-3 deletion ratio
   (against random-3, mean reference) and the top-3 Jaccard under 1% input noise.

After the training, it times every grid's full env step (physics, depth grid, reward, resets:
``experiments.bench_env.time_step``) at ``--bench-envs`` envs on the suburban scene, side by side
in one process (``--bench-rounds`` rounds, the best counts), so the sizes share the machine's state.

Every stage is a command that resumes; this script records each stage's numbers in
``<out>.json`` as it finishes (a killed run keeps them and skips them when run again with the same
settings), then writes ``<out>.md`` and ``<out>.png``.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import portable, portable_command, save_figure
from xuav_jax.scenes.splits import PAPER, TABLE_ROWS

RESULTS = Path(__file__).resolve().parent / "results"


def _grids(text: str) -> list[tuple[int, int]]:
    """``3,5,7,9`` (square) or ``3x7,5x5``."""
    import argparse

    out = []
    try:
        for part in (x.strip() for x in text.split(",") if x.strip()):
            r, x, c = part.partition("x")
            out.append((int(r), int(c if x else r)))
    except ValueError:
        out = []
    if not out or min(min(g) for g in out) < 1 or len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"--grids must be distinct sizes >= 1 like 3,5,7,9 or 3x7; got {text!r}")
    return out


def build_parser():
    from xuav_jax.config import PRESETS

    p = cli.OneLineParser(prog="python -m experiments.grid_ablation", description=__doc__.split("\n\n")[0])
    p.add_argument("--grids", type=_grids, default=_grids("3,5,7,9"), help="grid sizes: 3,5,7,9 (default) or RxC,...")
    p.add_argument("--seeds", type=cli.seed_list, default=[0, 1, 2], help="training seeds (default 0-2)")
    p.add_argument("--preset", default="gpu", choices=tuple(PRESETS), help="the recipe (default gpu)")
    p.add_argument("--set", dest="overrides", nargs="+", default=[], metavar="PATH=VALUE",
                   help="config overrides for every size (release seeds --set), e.g. train.total_env_steps=120000")
    p.add_argument("--episodes", type=cli.integer(1, 1000, "--episodes"), default=100, help="episodes per Table I row (default 100)")
    p.add_argument("--bench-envs", type=cli.integer(1, 1 << 20, "--bench-envs"), default=4096,
                   help="envs stepped at once when timing the step (default 4096)")
    p.add_argument("--bench-seconds", type=cli.number(0.1, "--bench-seconds"), default=3.0, help="time each step at least this long")
    p.add_argument("--bench-rounds", type=cli.integer(1, 100, "--bench-rounds"), default=3,
                   help="rounds of timing every grid's step side by side (default 3; the best counts)")
    p.add_argument("--trust-episodes", type=cli.integer(1, 2000, "--trust-episodes"), default=20,
                   help="episodes per committed scene the trust suite explains (default 20)")
    p.add_argument("--trust-windows", type=cli.integer(10, 100000, "--trust-windows"), default=300,
                   help="windows with an action per scene the trust suite explains (default 300)")
    p.add_argument("--bench-again", action="store_true", help="time the steps again even if the JSON holds side-by-side timings")
    p.add_argument("--trust-seeds", type=cli.seed_list, default=None, help="seeds whose policies the trust suite explains (default: all)")
    p.add_argument("--out", default=str(RESULTS / "grid_ablation"), help="output stem (default experiments/results/grid_ablation)")
    return p


def grid_sets(grid: tuple[int, int]) -> list[str]:
    return [f"env.camera.grid_rows={grid[0]}", f"env.camera.grid_cols={grid[1]}"]


def name(grid: tuple[int, int]) -> str:
    return f"{grid[0]}x{grid[1]}"


def _command(module: str, *args) -> None:
    """Run ``python -m module args`` here; its output goes to ours; a failure stops the ablation."""
    argv = [sys.executable, "-m", module, *map(str, args)]
    print("$ " + " ".join(argv[1:]), flush=True)
    done = subprocess.run(argv)
    if done.returncode:
        raise cli.UserError(f"{module} exited {done.returncode}")


def train_and_score(args, grid, folder: Path) -> dict:
    stem = folder / f"seeds_{name(grid)}"
    _command("xuav_jax.release", "seeds", "--preset", args.preset, "--seeds", ",".join(map(str, args.seeds)),
             "--episodes", args.episodes, "--runs-dir", folder / "runs", "--name", f"grid-{name(grid)}", "--out", stem,
             "--set", *grid_sets(grid), *args.overrides)
    result = json.loads(stem.with_suffix(".json").read_text())
    return {"file": portable(stem.with_suffix(".json")), "env_steps": result["env_steps"], "complete": result["complete"],
            "training_wall_clock_s": result["training_wall_clock_s"],
            "seeds": [{"seed": s["seed"], "policy_env_steps": s["policy_env_steps"],
                       "selection_success_rate": s["selection_success_rate"],
                       "rows": [{"scene": r["scene"], "scene_seed": r["scene_seed"], "success_rate": r["success_rate"]}
                                for r in s["rows"]]} for s in result["seeds"]],
            "summary": result["summary"]}


def bench(args, grids) -> dict:
    """env-steps/s of every grid's full step, timed side by side in this process: ``--bench-rounds``
    rounds, each timing every grid once (compiled once, warm after the first round); the best round counts."""
    import jax

    from experiments.bench_env import time_step
    from xuav_jax import tree
    from xuav_jax.config import preset
    from xuav_jax.sim.env import EnvConfig, make_env

    envs = {}
    for grid in grids:
        camera = tree.replace(preset(args.preset), {"env.camera.grid_rows": grid[0], "env.camera.grid_cols": grid[1]}).env.camera
        envs[name(grid)] = make_env(EnvConfig(camera=camera))
    cache, rounds = {}, {k: [] for k in envs}
    for _ in range(args.bench_rounds):
        for k, env in envs.items():
            rounds[k].append(time_step(env, args.bench_envs, 10, args.bench_seconds, cache=cache)["env_steps_per_s"])
    dev = jax.devices()[0]
    return {k: {"envs": args.bench_envs, "env_steps_per_s": max(r), "rounds": r, "device": f"{dev.platform}: {dev.device_kind}",
                "side_by_side": list(envs)} for k, r in rounds.items()}


def trust(args, grid, folder: Path) -> list[dict]:
    out = []
    for seed in args.trust_seeds or args.seeds:
        run = folder / "runs" / f"grid-{name(grid)}"
        policy = run / (f"seed-{seed}/policy.msgpack" if len(args.seeds) > 1 else "policy.msgpack")  # one seed: no seed folders
        d = folder / "trust" / name(grid) / f"seed-{seed}"
        recordings = []
        for scene in ("suburban", "urban"):
            rec = d / scene
            if not (rec / "episodes.npz").is_file():
                _command("xuav_jax.eval", "--scene", scene, "--episodes", args.trust_episodes, "--checkpoint", policy,
                         "--out", rec, "--quiet", "--set", *grid_sets(grid))
            recordings.append(rec / "episodes.npz")
        if not (d / "trust.json").is_file():
            _command("xuav_jax.explain.trust", "--scenes", "suburban", "urban", "--recordings", *recordings,
                     "--checkpoint", policy, "--methods", "occlusion", "--no-visual", "--ceiling-actions", 0,
                     "--windows-per-scene", args.trust_windows, "--min-windows", 20, "--out-dir", d, "--tag", "trust",
                     "--set", *grid_sets(grid))
        t = json.loads((d / "trust.json").read_text())
        r = t["results"]["occlusion@mean"]
        out.append({"seed": seed, "explained_actions": t["explained_actions"], "deletion_ratio_k3": r["deletion"]["mean"]["k3_ratio"],
                    "beats_random_k3": r["deletion"]["mean"]["k3_beats_random"], "jaccard_1pct": r["stability"]["1%"]["jaccard"],
                    "identical_text_1pct": r["stability"]["1%"]["identical_text"], "ms_per_window": r["ms_per_window"]})
    return out


def markdown(result: dict) -> str:
    label = lambda row: row[0][:3] + ("" if row[1] is None else f" {row[1]}")  # noqa: E731
    lines = [f"Grid ablation: recipe `{result['preset']}` ({', '.join(result['overrides']) or 'as committed'}), "
             f"seeds {', '.join(map(str, result['seeds']))}, {result['episodes']} episodes per Table I row; device {result['device']}.",
             "", "Table I success %, min / median over the seeds (paper: suburban 95, urban 97):", "",
             "| grid | inputs | env steps | " + " | ".join(label(r) for r in TABLE_ROWS) + " | rows every seed meets |",
             "|---" * (4 + len(TABLE_ROWS)) + "|"]
    for g in result["grids"]:
        s = {(r["scene"], r["scene_seed"]): r for r in g["train"]["summary"]}
        cells = [f"{100 * s[row]['min']:.0f} / {100 * s[row]['median']:.0f}" if row in s else "-" for row in TABLE_ROWS]
        meets = sum(1 for row in TABLE_ROWS if row in s and s[row]["min"] >= PAPER[row[0]])
        lines.append(f"| {g['grid']} | {g['inputs']} | {g['train']['env_steps']:,}{'' if g['train']['complete'] else ' (capped)'} | "
                     + " | ".join(cells) + f" | {meets}/{len(TABLE_ROWS)} |")
    lines += ["", "| grid | env-steps/s (full step) | deletion ratio k=3, median (min) | top-3 Jaccard 1% noise, median (min) "
              "| same text 1% noise, median | ms / window |", "|---|---|---|---|---|---|"]
    for g in result["grids"]:
        b, t = g.get("bench"), g.get("trust") or []
        med = lambda k: statistics.median(x[k] for x in t)  # noqa: E731
        lo = lambda k: min(x[k] for x in t)  # noqa: E731
        lines.append(f"| {g['grid']} | {b['env_steps_per_s']:,.0f} at {b['envs']:,} envs |" if b else f"| {g['grid']} | - |")
        lines[-1] += (f" {med('deletion_ratio_k3'):.2f} ({lo('deletion_ratio_k3'):.2f}) | {med('jaccard_1pct'):.3f} ({lo('jaccard_1pct'):.3f})"
                      f" | {100 * med('identical_text_1pct'):.0f}% | {med('ms_per_window'):.2f} |" if t else " - | - | - | - |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grids = result["grids"]
    x = list(range(len(grids)))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for scene, colour in (("suburban", "#1976d2"), ("urban", "#388e3c")):
        for i, g in enumerate(grids):
            rates = [100 * r["success_rate"] for s in g["train"]["seeds"] for r in s["rows"] if r["scene"] == scene]
            axes[0].scatter([i + (0.1 if scene == "urban" else -0.1)] * len(rates), rates, s=10, color=colour,
                            label=f"{scene} (rows x seeds)" if i == 0 else None)
        axes[0].axhline(PAPER[scene] * 100, color=colour, lw=0.8, ls="--")
    axes[0].set_title("Table I rows, every seed")
    axes[0].set_ylabel("success rate (%)")
    axes[0].legend(fontsize=8)
    axes[1].bar(x, [g["bench"]["env_steps_per_s"] if g.get("bench") else 0 for g in grids], color="#757575")
    axes[1].set_title(f"full env step, env-steps/s ({result['device']})")
    for i, g in enumerate(grids):
        t = g.get("trust") or []
        axes[2].scatter([i] * len(t), [s["deletion_ratio_k3"] for s in t], color="#d32f2f", s=14, label="deletion ratio k=3" if i == 0 else None)
    ax2 = axes[2].twinx()
    for i, g in enumerate(grids):
        t = g.get("trust") or []
        ax2.scatter([i] * len(t), [s["jaccard_1pct"] for s in t], color="#7b1fa2", marker="x", s=18, label="Jaccard, 1% noise" if i == 0 else None)
    axes[2].set_title("explanations (occlusion), every seed")
    axes[2].set_ylabel("top-3 vs random-3 deletion", color="#d32f2f")
    ax2.set_ylabel("top-3 Jaccard under 1% noise", color="#7b1fa2")
    for ax in axes:
        ax.set_xticks(x, [g["grid"] for g in grids])
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def run(args) -> int:
    import jax

    from xuav_jax.files import atomic_write_bytes

    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        raise UsageError(f"--out {out}: its folder does not exist")
    folder = out.parent / f"{out.name}_runs"
    folder.mkdir(exist_ok=True)
    dev = jax.devices()[0]
    setting = {"preset": args.preset, "seeds": args.seeds, "overrides": args.overrides, "episodes": args.episodes,
               "bench_envs": args.bench_envs, "trust_episodes": args.trust_episodes, "trust_windows": args.trust_windows,
               "trust_seeds": args.trust_seeds or args.seeds}
    previous = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    same = all(previous.get(k) == v for k, v in setting.items())
    grids = {g["grid"]: g for g in previous.get("grids", [])} if same else {}
    t0 = time.perf_counter()
    from xuav_jax.sim.features import STATE_FEATURES

    def save():
        result = {"command": portable_command("experiments.grid_ablation", sys.argv[1:]), "device": f"{dev.platform}: {dev.device_kind}",
                  **setting, "wall_clock_s": round(time.perf_counter() - t0 + (previous.get("wall_clock_s", 0.0) if same else 0.0), 1),
                  "grids": [grids[name(x)] for x in args.grids if name(x) in grids]}
        atomic_write_bytes(out.with_suffix(".json"), (json.dumps(result, indent=1) + "\n").encode())

    for grid in args.grids:  # training, Table I and the trust suite, grid by grid
        g = grids.setdefault(name(grid), {"grid": name(grid), "inputs": grid[0] * grid[1] + len(STATE_FEATURES)})
        for stage, fn in (("train", lambda: train_and_score(args, grid, folder)), ("trust", lambda: trust(args, grid, folder))):
            if stage in g:
                continue
            s0 = time.perf_counter()
            g[stage] = fn()
            g[f"{stage}_wall_clock_s"] = round(time.perf_counter() - s0, 1)
            save()
            print(f"grid {name(grid)}: {stage} done in {g[f'{stage}_wall_clock_s']:.0f} s", flush=True)
    if args.bench_again or not all(grids[name(x)].get("bench", {}).get("side_by_side") for x in args.grids):
        for k, b in bench(args, args.grids).items():  # every grid's step in one process, after the training
            grids[k]["bench"] = b
        save()
        print("the steps timed side by side: " + ", ".join(f"{k} {grids[k]['bench']['env_steps_per_s']:,.0f}/s" for k in grids), flush=True)
    result = json.loads(out.with_suffix(".json").read_text())
    atomic_write_bytes(out.with_suffix(".md"), markdown(result).encode())
    plot(result, out.with_suffix(".png"))
    print(markdown(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
