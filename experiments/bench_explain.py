"""Time one window's explanation on this machine: attribution + text, and the visual.

``python -m experiments.bench_explain`` uses the shipped policy on recorded (or freshly
simulated) suburban flights; each timing is the median over ``--repeats`` windows after three
warm-up calls.  Writes ``experiments/results/bench_explain.json``.  Targets (issue): attribution
and text <= 5 ms, visual <= 100 ms on this 2-core CPU.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from xuav_jax import cli
from xuav_jax.files import portable_command

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.bench_explain", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=50, help="windows timed")
    p.add_argument("--checkpoint", default=None, help="policy (default: the shipped one)")
    p.add_argument("--out", default=str(RESULTS / "bench_explain.json"), help="result JSON path")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    import jax

    from xuav_jax.explain import explain_window
    from xuav_jax.explain.attribution import make_window_gradients
    from xuav_jax.explain.visual import Renderer, VisualConfig, plot_visual, save_png, segments, visual_rgb
    from xuav_jax.flight.policy import load as load_policy_fn
    from xuav_jax.sim.env import make_env
    from xuav_jax.sim.rollout import run_episodes

    policy_fn, desc = load_policy_fn("sac", args.checkpoint)
    env = make_env("suburban")
    rec = run_episodes(env, jax.jit(policy_fn), 8, seed=1, record=True)
    grads_fn = make_window_gradients(policy_fn)
    renderer = Renderer(env, VisualConfig())
    rng = np.random.default_rng(0)
    windows = []
    for _ in range(args.repeats + 3):
        k = int(rng.integers(0, 8))
        length = int(rec["length"][k])
        windows.append((k, int(rng.integers(0, max(1, length - 5)))))

    t_text, t_visual, t_render = [], [], []
    out_raw = Path("runs") / "bench_explain_visual_raw.png"
    out_raw.parent.mkdir(exist_ok=True)
    for i, (k, w) in enumerate(windows):
        obs, act = rec["obs"][:, k], rec["action"][:, k]
        t0 = time.perf_counter()
        e = explain_window(grads_fn, obs, act, w, 5)
        t1 = time.perf_counter()
        image = renderer(rec["xy"][w, k], rec["yaw"][w, k])
        t2 = time.perf_counter()
        masks = segments(image, sorted({j for v in e.chosen.values() for j in v}), e.values, renderer.cfg)
        save_png(visual_rgb(image, masks), out_raw)
        t3 = time.perf_counter()
        if i >= 3:
            t_text.append(t1 - t0)
            t_render.append(t2 - t1)
            t_visual.append(t3 - t1)
    out_png = Path("runs") / "bench_explain_visual.png"
    tp = time.perf_counter()
    plot_visual(image, masks, out_png, "benchmark")
    t_plot = time.perf_counter() - tp
    med = lambda x: float(np.median(x) * 1e3)  # noqa: E731
    result = {
        "command": portable_command("experiments.bench_explain", sys.argv[1:] if argv is None else argv),
        "device": f"{jax.devices()[0].platform} ({platform.processor() or platform.machine()})",
        "policy": desc, "repeats": args.repeats,
        "attribution_and_text_ms": med(t_text),
        "visual_ms": med(t_visual),
        "visual_render_ms": med(t_render),
        "visual_includes": "re-render of the depth image, seed pixels, flood fill, colouring and PNG write (Pillow)",
        "annotated_matplotlib_figure_ms": t_plot * 1e3,
        "image_shape": list(image.shape),
        "targets_ms": {"attribution_and_text": 5.0, "visual": 100.0},
    }
    print(f"attribution + text: {result['attribution_and_text_ms']:.2f} ms (median of {args.repeats})")
    print(f"visual (render {image.shape[0]}x{image.shape[1]}, seed, flood fill, colour, PNG): {result['visual_ms']:.1f} ms; "
          f"the annotated matplotlib figure of the CLI takes {result['annotated_matplotlib_figure_ms']:.0f} ms more")
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
