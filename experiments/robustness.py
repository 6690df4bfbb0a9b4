"""Robustness to wind and to depth noise (the paper's future work), on the Table I protocol.

``python -m experiments.robustness [--policies P1,P2] [--winds 0,2,4,6,8] [--noise off,zed,2zed]``
flies each policy on the rows of Table I (the committed suburban and urban scenes and the
unseen layouts 1-3 of each kind, ``--episodes`` each, the episodes of ``python -m
xuav_jax.eval``) in every wind x noise condition: wind of mean speed W m/s in a random
direction per episode with Ornstein-Uhlenbeck gusts of ``--gust-ratio`` x W (m/s, 2 s
correlation time; :mod:`xuav_jax.sim.disturbances`), and depth noise off, ZED 2-like (sigma =
0.0033 d^2, 2% pixel dropout) or twice that.  Writes ``experiments/results/robustness.json``
(after every condition, so a killed sweep keeps what it measured) and a plot of success
against wind speed per scene and noise level.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"
ROWS = [(scene, seed) for scene in ("suburban", "urban") for seed in (None, 1, 2, 3)]
NOISE = {"off": (0.0, 0.0), "zed": (0.0033, 0.02), "2zed": (0.0066, 0.04)}


def _floats(text: str) -> list[float]:
    import argparse

    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values or min(values) < 0 or any(v != v for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated wind speeds >= 0 (m/s), got {text!r}")
    return values


def _noise(text: str) -> list[str]:
    import argparse

    names = [x for x in text.split(",") if x]
    if not names or any(n not in NOISE for n in names):
        raise argparse.ArgumentTypeError(f"noise levels must be among {', '.join(NOISE)}, got {text!r}")
    return names


def build_parser():
    p = cli.OneLineParser(prog="python -m experiments.robustness", description=__doc__.split("\n\n")[0])
    p.add_argument("--policies", default=None, help="comma-separated policy files (default: the shipped one)")
    p.add_argument("--winds", type=_floats, default=[0.0, 2.0, 4.0, 6.0, 8.0], help="mean wind speeds, m/s")
    p.add_argument("--gust-ratio", type=cli.number(0.0, "--gust-ratio"), default=0.2,
                   help="gust standard deviation as a share of the mean speed (default 0.2)")
    p.add_argument("--noise", type=_noise, default=list(NOISE), help=f"noise levels: {', '.join(NOISE)}")
    p.add_argument("--episodes", type=cli.integer(1, 1000, "--episodes"), default=100, help="episodes per row")
    p.add_argument("--rows", default="all", choices=("all", "committed"), help="every Table I row, or the committed scenes only")
    p.add_argument("--out", default=str(RESULTS / "robustness.json"), help="result JSON (and the plot beside it)")
    return p


def run(args) -> int:
    from xuav_jax.flight.policy import default_policy
    from xuav_jax.flight.table import evaluate
    from xuav_jax.sim.disturbances import DepthNoiseConfig, WindConfig
    from xuav_jax.sim.env import EnvConfig, make_env

    policies = [x for x in args.policies.split(",") if x] if args.policies else [str(default_policy())]
    missing = [p for p in policies if not Path(p).is_file()]
    if missing:
        raise UsageError(f"no such policy file: {', '.join(missing)}")
    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        raise UsageError(f"--out {out}: its folder does not exist")
    rows = ROWS if args.rows == "all" else [r for r in ROWS if r[1] is None]
    done = json.loads(out.read_text())["results"] if out.is_file() else []
    key = lambda r: (r["policy"], r["wind"], r["noise"], r["scene"], r["scene_seed"])  # noqa: E731
    have = {key(r) for r in done}
    t0 = time.perf_counter()
    envs = {}
    for scene, scene_seed in rows:
        for policy in policies:
            for noise in args.noise:
                for wind in args.winds:
                    if (policy, wind, noise, scene, scene_seed) in have:
                        continue
                    if (scene, scene_seed) not in envs:  # one build per layout; wind and noise share its tables
                        envs[(scene, scene_seed)] = make_env(EnvConfig(scene=scene, scene_seed=scene_seed))
                    k, drop = NOISE[noise]
                    base = envs[(scene, scene_seed)]
                    env = base.with_config(dataclasses.replace(
                        base.config, wind=WindConfig(mean_speed=wind, gust_intensity=args.gust_ratio * wind),
                        depth_noise=DepthNoiseConfig(range_noise=k, dropout=drop)))
                    row = evaluate(env.config, args.episodes, 0, "sac", policy, Path("runs") / "robustness", quiet=True,
                                   plot=False, env=env)
                    done.append({"policy": policy, "wind": wind, "noise": noise, "scene": scene, "scene_seed": scene_seed,
                                 "success_rate": row["success_rate"], "counts": row["counts"]})
                    print(f"{Path(policy).name} wind {wind:g} m/s, noise {noise}: {row['label']} {100 * row['success_rate']:.0f}%",
                          flush=True)
                    _write(out, args, done, time.perf_counter() - t0)
    _plot(done, out.with_suffix(".png"))
    return 0


def _write(out: Path, args, done: list, seconds: float) -> None:
    import jax

    from xuav_jax.files import atomic_write_bytes

    dev = jax.devices()[0]
    payload = {"command": portable_command("experiments.robustness", sys.argv[1:]), "device": f"{dev.platform}: {dev.device_kind}",
               "episodes": args.episodes, "gust_ratio": args.gust_ratio, "noise_levels": {k: NOISE[k] for k in args.noise},
               "wall_clock_s": round(seconds, 1), "results": done}
    atomic_write_bytes(out, (json.dumps(payload, indent=1) + "\n").encode())


def _plot(done: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = sorted({r["policy"] for r in done})
    noises = [n for n in NOISE if any(r["noise"] == n for r in done)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, scene in zip(axes, ("suburban", "urban")):
        for policy in policies:
            for noise, style in zip(noises, ("-", "--", ":")):
                pts = {}
                for r in done:
                    if (r["policy"], r["noise"], r["scene"]) == (policy, noise, scene):
                        pts.setdefault(r["wind"], []).append(r["success_rate"])
                winds = sorted(pts)
                ax.plot(winds, [100 * min(pts[w]) for w in winds], style, marker="o",
                        label=f"{Path(policy).parent.name or Path(policy).stem}, noise {noise} (worst row)")
        ax.axhline(95 if scene == "suburban" else 97, color="#d32f2f", lw=0.8)
        ax.set_title(f"{scene}: worst row of Table I")
        ax.set_xlabel("mean wind speed (m/s), gusts 20%")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (%)")
    axes[1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
