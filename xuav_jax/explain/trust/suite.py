"""The trust suite as one call: every attribution configuration measured on the same windows
(:func:`run_suite`), the paper's windows and steady ones; no printing (``progress`` hears each
configuration's summary)."""

from __future__ import annotations

import os
import platform
import time
from typing import Callable

import jax
import numpy as np

from xuav_jax.errors import UsageError
from xuav_jax.explain.attribution import DEFAULT_METHOD, DEFAULT_REFERENCE, METHODS, make_batched_attribution
from xuav_jax.explain.trust.bars import BARS, bar_values, check_bars, choose_default, config_names, relative_shortfall
from xuav_jax.explain.trust.metrics import (
    ceiling,
    chosen_features,
    deletion_metrics,
    direction_metrics,
    randomisation_metrics,
    single_deletion_effects,
    stability_metrics,
    steady_metrics,
    text_lines,
    vacant_share,
    xrl_bench,
)
from xuav_jax.explain.trust.timing import time_per_window, time_visual
from xuav_jax.explain.trust.windows import WINDOW, Windows, build_windows, chunked, make_actions, make_curves
from xuav_jax.flight.policy import load as load_policy_fn
from xuav_jax.sac import load_policy_params, policy_apply
from xuav_jax.sim import features
from xuav_jax.sim.env import EnvConfig


def evaluate_config(label: str, method: str, ref_name: str | None, ctx: dict) -> dict:
    """Every measurement of one configuration (``method`` against ``ref_name``, None for the gradient)."""
    w, params = ctx["windows"], ctx["params"]
    batched = make_batched_attribution(ctx["apply"], method)
    refs = w.references[ref_name or "mean"]

    def attribute_with(p, obs=None, windows: Windows = w):
        rs = windows.references[ref_name or "mean"]
        return chunked(lambda o, r: batched(p, o, r), windows.obs if obs is None else obs, rs)

    t0 = time.perf_counter()
    attr = attribute_with(params)  # (B, 2, F)
    seconds = time.perf_counter() - t0
    rows = attr[w.win, w.act]
    deletion, ctx["random_curves"] = deletion_metrics(ctx["curves"], params, w, rows, ctx["random_orders"],
                                                      ctx.get("random_curves"))
    chosen = chosen_features(rows, w.sign)
    lines = text_lines(w, rows, w.obs[:, 0])
    ms = time_per_window(ctx["policy_fn"], method, refs[0] if ref_name else None, w, ctx["timing_repeats"])
    r = {
        "method": method, "attribution_reference": ref_name,
        "deletion": deletion,
        "xrl_bench": xrl_bench(ctx["actions"], lambda x: attribute_with(params, x), params, w, attr, ctx["seed"]),
        "randomisation": randomisation_metrics(lambda p: attribute_with(p), params, w, rows),
        "stability": stability_metrics(lambda x: attribute_with(params, x), w, rows, lines, ctx["seed"]),
        "direction": direction_metrics(chosen, ctx["effects"]),
        "vacant_picks": vacant_share(chosen, w.obs[:, 0], w.win),
        "ms_per_window": ms["best_round_median"],
        "ms_per_window_with_visual": ms["best_round_median"] + ctx["visual_ms"]["best_round_median"],
        "ms_per_window_median": ms["median"],
        "ms_per_window_with_visual_median": ms["median"] + ctx["visual_ms"]["median"],
        "batched_ms_per_window": seconds / len(w.obs) * 1e3,
        "example_text": lines[:5],
    }
    steady = ctx.get("steady")
    if steady is not None and len(steady.win) and METHODS[method].uses_reference:
        srows = attribute_with(params, windows=steady)[steady.win, steady.act]
        r["steady"], ctx["steady_random_curves"] = steady_metrics(
            ctx["curves"], params, steady, srows, ctx["steady_random_orders"],
            lambda x: attribute_with(params, x, steady), ctx["seed"], ctx.get("steady_random_curves"))
    r["bars"] = check_bars(bar_values(r))
    r["relative_shortfall"] = relative_shortfall(r["bars"])
    return r


def run_suite(recs: dict, checkpoint: str, methods: list[str], env_config: EnvConfig = EnvConfig(), *,
              windows_per_scene: int = 750, steady_windows_per_scene: int = 250, min_windows: int = 1,
              random_draws: int = 8, timing_repeats: int = 100, visual: bool = True, ceiling_actions: int = 300,
              seed: int = 0, command: str = "", progress: Callable[[str, dict, float], None] | None = None) -> dict:
    """The report of the trust suite on the recordings ``recs`` (:func:`load_recordings`) explained
    with the policy in ``checkpoint``: every configuration of ``methods`` on the paper's windows
    (up to ``windows_per_scene`` per scene) and on steady windows (up to ``steady_windows_per_scene``;
    0 skips them); ``UsageError`` for fewer than ``min_windows`` paper windows.  ``progress(label,
    result, seconds)`` hears each configuration when it is measured."""
    w = build_windows(recs, windows_per_scene, seed)
    if len(w.obs) < min_windows:
        raise UsageError(f"only {len(w.obs)} windows with a distinguishable action in the recordings, fewer than "
                         f"--min-windows {min_windows}: record more episodes (python -m xuav_jax.eval --episodes N)")
    steady = build_windows(recs, steady_windows_per_scene, seed, steady=True) if steady_windows_per_scene else None
    layout = env_config.camera.layout
    params, _ = load_policy_params(checkpoint, action_size=features.NUM_ACTIONS, contract=env_config.contract)
    policy_fn, desc = load_policy_fn("sac", checkpoint, env_config.contract)
    rng = np.random.default_rng(seed)
    m = len(w.win)

    def orders(count):
        return np.stack([np.stack([rng.permutation(layout.num_features) for _ in range(count)])
                         for _ in range(random_draws)])

    ctx = {
        "windows": w, "steady": steady, "params": params, "apply": policy_apply, "policy_fn": policy_fn, "seed": seed,
        "curves": make_curves(policy_apply), "actions": make_actions(policy_apply), "random_orders": orders(m),
        "timing_repeats": timing_repeats,
        "visual_ms": (time_visual(w, recs, min(30, timing_repeats), env_config) if visual
                      else {"median": 0.0, "best_round_median": 0.0}),
    }
    if steady is not None:
        ctx["steady_random_orders"] = orders(len(steady.win))
    ctx["effects"] = single_deletion_effects(make_batched_attribution(policy_apply, "occlusion"), params, w)
    results = {}
    for label, method, ref_name in config_names(methods):
        t0 = time.perf_counter()
        results[label] = evaluate_config(label, method, ref_name, ctx)
        if progress is not None:
            progress(label, results[label], time.perf_counter() - t0)
    code_default = DEFAULT_METHOD if not METHODS[DEFAULT_METHOD].uses_reference else f"{DEFAULT_METHOD}@{DEFAULT_REFERENCE}"
    return {
        "command": command,
        "device": f"{jax.devices()[0].platform} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)",
        "policy": desc, "scenes": list(recs), "window": WINDOW, "windows": int(len(w.obs)),
        "windows_per_scene": {s: int(np.sum(w.scene == s)) for s in recs},
        "steady_windows": 0 if steady is None else int(len(steady.obs)),
        "steady_held_actions": 0 if steady is None else int(len(steady.win)),
        "features": int(w.obs.shape[-1]), "explained_actions": int(m), "random_draws": random_draws, "seed": seed,
        "visual_ms": ctx["visual_ms"], "load_average": list(os.getloadavg()),
        "bars": {k: f"{v[0]} {v[1]:g}: {v[2]}" for k, v in BARS.items()},
        "chosen_default": choose_default(results), "code_default": code_default,
        "ceiling": ceiling(params, w, ceiling_actions, seed) if ceiling_actions else None,
        "results": results,
    }
