"""Wind without losing calm air (issue 25 item 4): a wind recipe's seeds against the shipped policy.

    python -m xuav_jax.release seeds --preset gpu-wind --seeds 0-2 --name seeds-gpu-wind \\
        --out experiments/results/seeds_gpu-wind_recipe        # trains, scores the calm Table I rows
    python -m experiments.wind_recipe --run-dir runs/seeds-gpu-wind --seeds 0-2

flies every seed's policy and the shipped one on the eight Table I rows in calm air with a
noiseless camera and at ``--wind`` m/s mean wind (a random direction per episode, gusts of
``--gust-ratio`` x the mean, 2 s correlation time) with ZED 2-like depth noise (sigma = 0.0033
d^2, 2% dropout): ``--episodes`` per row, the episodes of ``python -m xuav_jax.eval`` (seed 0),
all policies of a condition in one batched program.  The bar, fixed before any number was
seen: on every row, each seed's calm-air success within 1 point of the shipped policy's and
>= 95% in the wind.  Writes ``<out>.json`` (after each row, so a killed run keeps what it
measured and resumes), ``<out>.md`` and ``<out>.png``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import portable, portable_command, save_figure
from xuav_jax.scenes.splits import TABLE_ROWS

RESULTS = Path(__file__).resolve().parent / "results"
ZED = (0.0033, 0.02)
CALM_POINTS = 1.0  # a seed's calm-air success may be at most this many points below the shipped policy's
WIND_BAR = 95.0  # and at least this in the wind, on every row


def build_parser():
    p = cli.OneLineParser(prog="python -m experiments.wind_recipe", description=__doc__.split("\n\n")[0])
    p.add_argument("--run-dir", required=True, help="the wind recipe's run folder (release seeds --name): seed-<k>/policy.msgpack")
    p.add_argument("--seeds", type=cli.seed_list, default=[0, 1, 2], help="seeds of the run folder to fly (default 0-2)")
    p.add_argument("--wind", type=cli.number(0.0, "--wind"), default=6.0, help="mean wind speed, m/s (default 6)")
    p.add_argument("--gust-ratio", type=cli.number(0.0, "--gust-ratio"), default=0.2,
                   help="gust standard deviation as a share of the mean speed (default 0.2)")
    p.add_argument("--episodes", type=cli.integer(1, 1000, "--episodes"), default=100, help="episodes per row (default 100)")
    p.add_argument("--out", default=str(RESULTS / "wind_recipe"), help="output stem (default experiments/results/wind_recipe)")
    return p


def conditions(wind: float, gust_ratio: float) -> dict:
    """The two flight conditions: calm air with a noiseless camera, and the wind with ZED noise."""
    from xuav_jax.sim.disturbances import DepthNoiseConfig, WindConfig

    return {"calm": (WindConfig(), DepthNoiseConfig()),
            "wind": (WindConfig(mean_speed=wind, gust_intensity=gust_ratio * wind),
                     DepthNoiseConfig(range_noise=ZED[0], dropout=ZED[1]))}


def verdict(rows: list[dict], seeds: list[int]) -> dict:
    """Per row: the shipped policy's calm rate, each seed's calm and wind rates, min over seeds, and whether the bar holds."""
    out = []
    for r in rows:
        calm, wind, shipped = r["calm"]["seeds"], r["wind"]["seeds"], 100 * r["calm"]["shipped"]
        out.append({"scene": r["scene"], "scene_seed": r["scene_seed"], "shipped_calm": shipped,
                    "shipped_wind": 100 * r["wind"]["shipped"],
                    "calm": [100 * x for x in calm], "wind": [100 * x for x in wind],
                    "min_calm": 100 * min(calm), "min_wind": 100 * min(wind),
                    "calm_holds": 100 * min(calm) >= shipped - CALM_POINTS, "wind_holds": 100 * min(wind) >= WIND_BAR})
    return {"rows": out, "holds": bool(out) and len(out) == len(TABLE_ROWS) and all(x["calm_holds"] and x["wind_holds"] for x in out)}


def markdown(result: dict) -> str:
    v = result["verdict"]
    label = lambda r: r["scene"] + ("" if r["scene_seed"] is None else f" {r['scene_seed']}")  # noqa: E731
    seeds = result["seeds"]
    lines = [f"Wind recipe `{result['run_dir']}`, seeds {', '.join(map(str, seeds))}; {result['episodes']} episodes per row; "
             f"wind {result['wind']:g} m/s mean, gusts {result['gust_ratio']:g} x mean, ZED 2-like noise; device {result['device']}.",
             "",
             "| row | shipped calm | " + " | ".join(f"seed {s} calm" for s in seeds) + " | min calm (bar) | shipped wind | "
             + " | ".join(f"seed {s} wind" for s in seeds) + f" | min wind (bar {WIND_BAR:g}) |",
             "|---" * (4 + 2 * len(seeds) + 1) + "|"]
    for r in v["rows"]:
        lines.append(f"| {label(r)} | {r['shipped_calm']:.0f} | " + " | ".join(f"{x:.0f}" for x in r["calm"])
                     + f" | {r['min_calm']:.0f} ({r['shipped_calm'] - CALM_POINTS:.0f}) {'ok' if r['calm_holds'] else 'MISS'} | "
                     + f"{r['shipped_wind']:.0f} | " + " | ".join(f"{x:.0f}" for x in r["wind"])
                     + f" | {r['min_wind']:.0f} {'ok' if r['wind_holds'] else 'MISS'} |")
    lines += ["", f"Every row within {CALM_POINTS:g} point of the shipped policy in calm air and >= {WIND_BAR:g}% in the wind, "
              f"on every seed: **{'yes' if v['holds'] else 'no'}**."]
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["verdict"]["rows"]
    labels = [r["scene"][:3] + ("" if r["scene_seed"] is None else str(r["scene_seed"])) for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, cond in zip(axes, ("calm", "wind")):
        for i, r in enumerate(rows):
            ax.scatter([i] * len(r[cond]), r[cond], color="#1976d2", s=18, zorder=3, label="seeds" if i == 0 else None)
            ax.scatter([i], [r[f"shipped_{cond}"]], color="black", marker="_", s=300, zorder=4,
                       label="shipped policy" if i == 0 else None)
        if cond == "wind":
            ax.axhline(WIND_BAR, color="#d32f2f", lw=0.8, ls="--", label=f"bar {WIND_BAR:g}%")
        ax.set_xticks(range(len(rows)), labels)
        ax.set_title("calm air, noiseless" if cond == "calm" else f"{result['wind']:g} m/s wind, gusts, ZED noise")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (%)")
    axes[1].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def run(args) -> int:
    import jax

    from xuav_jax.flight.policy import default_policy
    from xuav_jax.files import atomic_write_bytes
    from xuav_jax.sac.checkpoint import load_policy_params
    from xuav_jax.sac.selection import success_rates
    from xuav_jax.sim.env import EnvConfig, make_env

    run_dir = Path(args.run_dir)
    paths = [run_dir / (f"seed-{s}/policy.msgpack" if len(args.seeds) > 1 else "policy.msgpack") for s in args.seeds]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise UsageError(f"no policy {missing[0]} (train it with release seeds --name {run_dir.name})")
    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        raise UsageError(f"--out {out}: its folder does not exist")
    loaded = [load_policy_params(p)[0] for p in [*paths, default_policy()]]
    params = jax.tree.map(lambda *x: jax.numpy.stack(x), *loaded)  # the seeds, then the shipped policy
    n = len(loaded)
    keys = jax.numpy.tile(jax.random.split(jax.random.PRNGKey(0), args.episodes), (n, 1))
    setting = {"run_dir": portable(run_dir), "seeds": args.seeds, "wind": args.wind, "gust_ratio": args.gust_ratio,
               "episodes": args.episodes}
    previous = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").is_file() else {}
    rows = previous.get("measured", []) if all(previous.get(k) == v for k, v in setting.items()) else []
    have = {(r["scene"], r["scene_seed"]) for r in rows}
    dev = jax.devices()[0]
    t0 = time.perf_counter()
    for scene, scene_seed in TABLE_ROWS:
        if (scene, scene_seed) in have:
            continue
        base = make_env(EnvConfig(scene=scene, scene_seed=scene_seed))
        row = {"scene": scene, "scene_seed": scene_seed}
        for name, (wind, noise) in conditions(args.wind, args.gust_ratio).items():
            env = base.with_config(dataclasses.replace(base.config, wind=wind, depth_noise=noise))
            rates = success_rates(env, params, args.episodes, keys)
            row[name] = {"seeds": [r["success_rate"] for r in rates[:-1]], "shipped": rates[-1]["success_rate"],
                         "counts": [r["counts"] for r in rates]}
        rows.append(row)
        print(f"{scene} {scene_seed or 'committed'}: calm " + " ".join(f"{100 * x:.0f}" for x in row["calm"]["seeds"])
              + f" (shipped {100 * row['calm']['shipped']:.0f}); wind " + " ".join(f"{100 * x:.0f}" for x in row["wind"]["seeds"])
              + f" (shipped {100 * row['wind']['shipped']:.0f})", flush=True)
        result = {"command": portable_command("experiments.wind_recipe", sys.argv[1:]), "device": f"{dev.platform}: {dev.device_kind}",
                  **setting, "policies": [portable(p) for p in [*paths, default_policy()]],
                  "wall_clock_s": round(time.perf_counter() - t0 + (previous.get("wall_clock_s", 0.0) if have else 0.0), 1),
                  "measured": rows, "verdict": verdict(rows, args.seeds)}
        atomic_write_bytes(out.with_suffix(".json"), (json.dumps(result, indent=1) + "\n").encode())
    result = json.loads(out.with_suffix(".json").read_text())
    atomic_write_bytes(out.with_suffix(".md"), markdown(result).encode())
    plot(result, out.with_suffix(".png"))
    print(markdown(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
