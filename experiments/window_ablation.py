"""How the moving window's size changes the explanations (the paper's future work).

``python -m experiments.window_ablation [--sizes 1,3,5,10,20] [--method shapley --reference mean]``
takes the trust suite's explained actions (windows with a distinguishable action by the
paper's 5-step classes, Fig. 2, from the recordings of both scenes; see
:mod:`xuav_jax.explain.trust`) and explains each one with an attribution averaged
over W steps from the same start, for each W, measuring:

* faithfulness: the trust suite's deletion bar at k = 3 (the top 3 against 3 random
  features, both references: ratio of the mean action changes and the share it beats);
* stability: the top-3 Jaccard index between the window starting at the step and the one
  starting a step later, and under 1% input noise;
* latency: ms per window (attribution and text, jitted, on this CPU).

Writes ``experiments/results/window_ablation.json`` and a plot beside it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from xuav_jax import cli
from xuav_jax.errors import UsageError
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"


def _sizes(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values or min(values) < 1 or max(values) > 100:
        raise argparse.ArgumentTypeError(f"window sizes must be integers in [1, 100], got {text!r}")
    return values


def build_parser():
    from xuav_jax.explain.attribution import DEFAULT_METHOD, DEFAULT_REFERENCE, METHODS

    p = cli.OneLineParser(prog="python -m experiments.window_ablation", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=_sizes, default=[1, 3, 5, 10, 20], help="window sizes in control steps")
    p.add_argument("--method", default=DEFAULT_METHOD, choices=tuple(METHODS), help="attribution method")
    p.add_argument("--reference", default=DEFAULT_REFERENCE, choices=("mean", "vacant"), help="its reference")
    p.add_argument("--windows-per-scene", type=cli.integer(1, None, "--windows-per-scene"), default=500)
    p.add_argument("--random-draws", type=cli.integer(1, None, "--random-draws"), default=8)
    p.add_argument("--timing-repeats", type=cli.integer(1, None, "--timing-repeats"), default=50)
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recordings name)")
    p.add_argument("--seed", type=cli.seed, default=0)
    p.add_argument("--out", default=str(RESULTS / "window_ablation.json"))
    return p


def resized(base, recs: dict, size: int, shift: int = 0):
    """``base`` (the suite's windows) with each window's observations W = ``size`` steps from its
    start (+ ``shift``); windows that would run past their episode are dropped (with their actions)."""
    from xuav_jax.explain.trust import Windows

    keep = [b for b in range(len(base.obs))
            if base.start[b] + shift + size <= int(recs[str(base.scene[b])]["length"][base.episode[b]])]
    index = {b: i for i, b in enumerate(keep)}
    obs = np.stack([recs[str(base.scene[b])]["obs"][base.start[b] + shift: base.start[b] + shift + size, base.episode[b]]
                    for b in keep]).astype(np.float32)
    m = [j for j, b in enumerate(base.win) if b in index]
    return Windows(obs, base.actions[keep], base.scene[keep], base.episode[keep], base.start[keep] + shift,
                   {k: v[keep] for k, v in base.references.items()}, base.feature_std[keep],
                   np.asarray([index[base.win[j]] for j in m]), base.act[m], base.sign[m], [base.cls[j] for j in m], base.layout), m


def run(args) -> int:
    import jax

    import xuav_jax.explain.trust as T
    from xuav_jax.explain.attribution import make_batched_attribution
    from xuav_jax.flight.policy import load as load_policy
    from xuav_jax.sac import load_policy_params, policy_apply
    from xuav_jax.sim import features

    out = Path(args.out)
    if not out.resolve().parent.is_dir():
        raise UsageError(f"--out {out}: its folder does not exist")
    recs, checkpoint = T.load_recordings(list(T.SCENES), None, args.checkpoint,
                                         notify=lambda message: print(message, file=sys.stderr))
    base = T.build_windows(recs, args.windows_per_scene, args.seed)
    params, _ = load_policy_params(checkpoint, features.NUM_FEATURES, features.NUM_ACTIONS)
    policy_fn, desc = load_policy("sac", checkpoint)
    batched = make_batched_attribution(policy_apply, args.method)
    curves = T.make_curves(policy_apply)
    rng = np.random.default_rng(args.seed)
    rows = []
    for size in args.sizes:
        t0 = time.perf_counter()
        w, kept = resized(base, recs, size)
        nxt, kept_next = resized(base, recs, size, shift=1)
        refs = w.references[args.reference]
        attribute = lambda obs, refs=refs: T._chunked(lambda o, r: batched(params, o, r), obs, refs)  # noqa: E731
        attr = attribute(w.obs)[w.win, w.act]
        orders = np.stack([np.stack([rng.permutation(features.NUM_FEATURES) for _ in range(len(w.win))])
                           for _ in range(args.random_draws)])
        deletion, _ = T.deletion_metrics(curves, params, w, attr, orders)
        chosen = T.chosen_features(attr, w.sign)
        lines = T.text_lines(w, attr, w.obs[:, 0])
        stability = T.stability_metrics(lambda x: attribute(x), w, attr, lines, args.seed)
        attr_next = T._chunked(lambda o, r: batched(params, o, r), nxt.obs, nxt.references[args.reference])[nxt.win, nxt.act]
        common = sorted(set(kept) & set(kept_next))
        pos, pos_next = {j: i for i, j in enumerate(kept)}, {j: i for i, j in enumerate(kept_next)}
        chosen_next = T.chosen_features(attr_next, nxt.sign)
        consecutive = float(np.mean([T.jaccard(chosen[pos[j]], chosen_next[pos_next[j]]) for j in common]))
        ms = T.time_per_window(policy_fn, args.method, refs[0], w, args.timing_repeats)
        row = {"window": size, "explained_actions": int(len(w.win)),
               "k3_ratio": {r: deletion[r]["k3_ratio"] for r in deletion},
               "k3_beats_random": {r: deletion[r]["k3_beats_random"] for r in deletion},
               "deletion_area": {r: deletion[r]["area"]["top"]["deletion"] for r in deletion},
               "jaccard_consecutive": consecutive, "jaccard_noise_1pct": stability["1%"]["jaccard"],
               "identical_text_1pct": stability["1%"]["identical_text"],
               "ms_per_window": ms["best_round_median"], "ms_per_window_median": ms["median"]}
        rows.append(row)
        print(f"W={size:2d}: k3 x{row['k3_ratio']['mean']:.2f}/{row['k3_ratio']['vacant']:.2f}, consecutive Jaccard "
              f"{consecutive:.2f}, noise Jaccard {row['jaccard_noise_1pct']:.2f}, {row['ms_per_window']:.2f} ms "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    dev = jax.devices()[0]
    payload = {"command": portable_command("experiments.window_ablation", sys.argv[1:]), "device": f"{dev.platform}: {dev.device_kind}",
               "policy": desc, "method": args.method, "reference": args.reference, "rows": rows}
    out.write_text(json.dumps(payload, indent=1) + "\n")
    _plot(rows, out.with_suffix(".png"), f"{args.method}@{args.reference}")
    return 0


def _plot(rows: list[dict], path: Path, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = [r["window"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ref, style in (("mean", "o-"), ("vacant", "s--")):
        axes[0].plot(sizes, [r["k3_ratio"][ref] for r in rows], style, label=f"{ref} reference")
    axes[0].axhline(3.0, color="#d32f2f", lw=0.8)
    axes[0].set_title("deletion at k=3: top-3 / random-3")
    axes[0].legend(fontsize=8)
    axes[1].plot(sizes, [r["jaccard_consecutive"] for r in rows], "o-", label="next window")
    axes[1].plot(sizes, [r["jaccard_noise_1pct"] for r in rows], "s--", label="1% noise")
    axes[1].set_title("top-3 Jaccard")
    axes[1].legend(fontsize=8)
    axes[2].plot(sizes, [r["ms_per_window"] for r in rows], "o-")
    axes[2].set_title("ms per window (CPU)")
    for ax in axes:
        ax.set_xlabel("window (control steps, 10 Hz)")
        ax.grid(alpha=0.3)
    fig.suptitle(f"window size, {label}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    return cli.main(run, build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
