"""Can the explanations be trusted?  Every attribution method against the same tests.

``python -m xuav_jax.explain.trust`` reads the evaluation recordings of both scenes
(``runs/eval/<scene>/episodes.npz``; re-made with ``python -m xuav_jax.eval``'s defaults when
missing or flown by other weights), takes up to ``--windows-per-scene`` non-overlapping
windows of 5 steps with a distinguishable action (Fig. 2) from each, and for every method of
:data:`xuav_jax.explain.attribution.METHODS` (each method with a reference once per reference)
measures, per explained action (a window's velocity or yaw-rate action with a class other
than ``-``; ``s`` = +1 for an increase / right turn, -1 for a decrease / left turn):

* **Deletion / insertion** (k = 1..F, F = 29 features for the 5 x 5 grid; references ``mean`` and ``vacant``): the features are
  ranked by ``s * attribution`` (most supportive first, as the text chooses them); deleting
  the top k (setting them to the reference at every step of the window) should remove the
  most of the explained direction, ``D_k = s * (a(x) - a(x with top k deleted))``; inserting
  them into the reference should restore it, ``I_k = s * (a(reference with top k of x) -
  a(reference))`` (``a``: the window-mean action).  Top-k, random-k (``--random-draws``
  random orders per action, the same for every method) and bottom-k; areas are the mean
  over k.  The bar at k = 3: ``|a(x) - a(x with top 3 deleted)|`` against the same for 3
  random features: ratio of the means, and the share of explained actions where the top 3
  move the action more than a random 3 (averaged over the random draws).
* **XRL-Bench at k = 3** (Xiong et al., KDD 2024; ``fuxiAIlab/xrl-bench``, features ranked by
  ``|attribution|``): AIM / AUM, the share of explained actions whose class is unchanged
  when the 3 most / least important features are zeroed (their "accuracy" for a discrete
  action; lower AIM and higher AUM are better); PGI / PGU, the mean ``|a(x) - a(x')|`` when
  those features get Gaussian noise of 0.5 times their recording standard deviation (higher
  PGI, lower PGU are better); RIS, ``||(e - e') / max(e, 0.001)|| / ||(x - x') / max(x,
  0.001)||`` with every feature so perturbed (their clipping, as written; the max over
  explained actions is XRL-Bench's number, the median is shown beside it; lower is better).
* **Model-parameter randomisation** (Adebayo et al. 2018): the actor's layers re-initialised
  (Flax's default: LeCun-normal kernels, zero biases; the observation normaliser kept),
  cascading from the head down and one layer at a time; Spearman rank correlation over the
  F features between the attribution of the trained and the randomised policy, of
  ``|attribution|`` (the bar) and signed.
* **Stability**: Gaussian noise of 1 % and 5 % of each feature's standard deviation over its
  scene's recording (XRL-Bench's scaling; at 1 % the paper's gradient keeps its top-3 set in
  about 85 % of cases, the issue's figure) on every step of the window, depth cells kept in
  [0, 1]; the top-3 sets' Jaccard index and the share of identical text lines.
* **Direction**: the share of chosen features (the text's) whose own deletion removes some of
  the explained direction, ``s * (a(x) - a(x with feature i deleted)) > 0``, against each
  reference; the bar takes the method's own reference (what its contributions are measured
  against), the gradient, having none, the worse of the two.
* **Time per window**: one window's attribution and text on this CPU (jitted; the bar takes
  the smallest of 5 rounds' medians, as other processes on a shared CPU only add time, and
  the overall median is shown too), and the visual (re-render, flood fill, PNG) on top.

Writes ``<out-dir>/<tag>.json``, ``<tag>_deletion.png`` and ``<tag>_insertion.png`` (one panel
per method) and ``<tag>.md`` (the tables); prints the bars and the method they choose.
``--set env.PATH=VALUE`` / ``--env.PATH V``: the env a re-made recording and the visual fly.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path("results")  # the project's record (the README cites it); relative to where it runs
SCENES = ("suburban", "urban")
WINDOW = 5
MAX_WINDOWS_PER_SCENE = 20_000
"""the most windows per scene the suite takes (each window's steps are re-flown; 750 by default)"""
K_BAR = 3
NOISE_LEVELS = (0.01, 0.05)
XRL_NOISE_STD = 0.5  # XRL-Bench's get_normal_perturbed_inputs: N(0, (0.5 * feature std)^2)
CHUNK = 128  # windows per jitted call
LAYERS = ("hidden_0", "hidden_1", "head")

BARS = {
    "deletion_ratio_k3": (">=", 3.0, "top-3 deletion moves the action >= 3x as much as random-3 (both references)"),
    "beats_random_k3": (">=", 0.90, "top-3 beats random-3 in >= 90% of explained actions (both references)"),
    "direction_agreement": (">=", 0.90, "chosen features push the explained way in >= 90% (own reference)"),
    "jaccard_1pct": (">=", 0.95, "top-3 Jaccard >= 0.95 under 1% noise"),
    "identical_text_1pct": (">=", 0.90, "identical text >= 90% under 1% noise"),
    "spearman_full_randomisation": ("<=", 0.20, "Spearman (|attribution|) <= 0.2 after full randomisation"),
    "ms_per_window": ("<=", 5.0, "attribution + text <= 5 ms per window"),
    "ms_per_window_with_visual": ("<=", 100.0, "with the visual <= 100 ms per window"),
}


from xuav_jax import cli  # noqa: E402
from xuav_jax.cli import UsageError  # noqa: E402  (a bad argument: one line, exit status 2)
from xuav_jax.files import atomic_write_bytes, save_figure  # noqa: E402

# ------------------------------------------------------------------ data

@dataclasses.dataclass
class Windows:
    """The explained windows and actions of the suite (B windows, M explained actions)."""

    obs: np.ndarray  # (B, W, F)
    actions: np.ndarray  # (B, W, 2) recorded
    scene: np.ndarray  # (B,) scene name
    episode: np.ndarray  # (B,)
    start: np.ndarray  # (B,)
    references: dict  # name -> (B, F): the window's scene's reference
    feature_std: np.ndarray  # (B, F): the scene recording's standard deviation
    win: np.ndarray  # (M,) window of each explained action
    act: np.ndarray  # (M,) action index
    sign: np.ndarray  # (M,) +1 / -1
    cls: list  # (M,) Fig. 2 class
    layout: object = None  # the recordings' depth grid (xuav_jax.sim.features.FeatureLayout)


def scene_windows(rec: dict, rng: np.random.Generator, per_scene: int) -> list[tuple[int, int]]:
    """(episode, start) of up to ``per_scene`` random non-overlapping windows with an action."""
    from xuav_jax.explain import distinguishable_windows

    found = []
    for k in range(rec["obs"].shape[1]):
        n = int(rec["length"][k])
        found += [(k, w) for w in distinguishable_windows(rec["action"][:n, k], WINDOW, step=WINDOW)]
    if len(found) > per_scene:
        keep = np.sort(rng.choice(len(found), per_scene, replace=False))
        found = [found[i] for i in keep]
    return found


def build_windows(recordings: dict, per_scene: int, seed: int) -> Windows:
    """Windows of every scene's recording, their references and explained actions (the
    recordings are of one depth grid: their ``layout``, 5 x 5 where they name none)."""
    from xuav_jax.explain import action_classes
    from xuav_jax.explain.attribution import REFERENCES, recording_mean, reference_vector
    from xuav_jax.explain.classes import NONE, sign_of
    from xuav_jax.sim import features

    rng = np.random.default_rng(seed)
    obs, acts, scene, episode, start, std = [], [], [], [], [], []
    refs = {name: [] for name in REFERENCES}
    for name, rec in recordings.items():
        mean = recording_mean(rec["obs"], rec["length"])
        valid = np.arange(rec["obs"].shape[0])[:, None] < rec["length"][None, :]
        sd = rec["obs"][valid].std(axis=0)
        for k, w in scene_windows(rec, rng, per_scene):
            obs.append(rec["obs"][w:w + WINDOW, k])
            acts.append(rec["action"][w:w + WINDOW, k])
            scene.append(name), episode.append(k), start.append(w), std.append(sd)
            for r in REFERENCES:
                refs[r].append(reference_vector(r, mean))
    win, act, sign, cls = [], [], [], []
    for b, a in enumerate(acts):
        for i, (name, c) in enumerate(action_classes(a).items()):
            if c != NONE:
                win.append(b), act.append(i), sign.append(sign_of(c)), cls.append(c)
    assert features.ACTION_NAMES == tuple(action_classes(acts[0]))
    return Windows(np.asarray(obs, np.float32), np.asarray(acts, np.float32), np.asarray(scene),
                   np.asarray(episode), np.asarray(start), {r: np.asarray(v, np.float32) for r, v in refs.items()},
                   np.asarray(std, np.float32), np.asarray(win), np.asarray(act), np.asarray(sign, np.float32), cls,
                   next(iter(recordings.values())).get("layout", features.DEFAULT_LAYOUT))


# ------------------------------------------------------------------ jitted pieces

def _chunked(fn, *arrays, chunk: int = CHUNK):
    """``fn`` over leading-axis chunks of ``arrays``, outputs concatenated (numpy)."""
    n = len(arrays[0])
    outs = [fn(*(a[i:i + chunk] for a in arrays)) for i in range(0, n, chunk)]
    if isinstance(outs[0], tuple):
        return tuple(np.concatenate([np.asarray(o[j]) for o in outs]) for j in range(len(outs[0])))
    return np.concatenate([np.asarray(o) for o in outs])


def make_curves(apply_fn):
    """Jitted ``(params, obs (m, W, F), ref (m, F), order (m, F), act (m,), sign (m,))`` ->
    deletion signed, deletion magnitude and insertion signed, each (m, F) for k = 1..F."""
    import jax
    import jax.numpy as jnp

    @jax.jit
    def curves(params, obs, ref, order, act, sign):
        n = obs.shape[-1]
        rank = jnp.argsort(order, axis=1)  # rank[m, i]: position of feature i in the order
        top = (rank[:, None, :] < jnp.arange(1, n + 1)[None, :, None])[:, :, None, :]  # (m, K, 1, n)
        x, r = obs[:, None], ref[:, None, None, :]
        pick = lambda a: jnp.take_along_axis(a, act.reshape((-1,) + (1,) * (a.ndim - 1)), axis=-1)[..., 0]  # noqa: E731
        base = pick(apply_fn(params, obs).mean(axis=1))[:, None]
        deleted = pick(apply_fn(params, jnp.where(top, r, x)).mean(axis=2))
        inserted = pick(apply_fn(params, jnp.where(top, x, r)).mean(axis=2))
        at_ref = pick(apply_fn(params, ref))[:, None]
        s = sign[:, None]
        return s * (base - deleted), jnp.abs(base - deleted), s * (inserted - at_ref)

    return curves


def make_actions(apply_fn):
    """Jitted ``(params, obs (..., F)) -> actions (..., 2)``."""
    import jax

    return jax.jit(apply_fn)


# ------------------------------------------------------------------ metrics

def rankings(attr: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Feature orders (M, F), most supportive of the explained direction first."""
    return np.argsort(-attr * sign[:, None], axis=1, kind="stable")


def deletion_metrics(curves_fn, params, w: Windows, attr_rows: np.ndarray, random_orders: np.ndarray,
                     random_curves: dict | None = None) -> tuple[dict, dict]:
    """Deletion / insertion curves and the k = 3 bar against both references.

    ``attr_rows`` (M, F) the explained actions' attributions; ``random_orders`` (R, M, F).
    Returns (metrics, random curves) so the random curves are computed once for all methods.
    """
    top = rankings(attr_rows, w.sign)
    orders = {"top": top, "bottom": top[:, ::-1]}
    out, rand_cache = {}, random_curves or {}
    for ref_name, ref_all in w.references.items():
        obs, ref = w.obs[w.win], ref_all[w.win]
        res = {name: _chunked(lambda *a: curves_fn(params, *a), obs, ref, o, w.act, w.sign)
               for name, o in orders.items()}
        if ref_name not in rand_cache:
            rand_cache[ref_name] = [_chunked(lambda *a: curves_fn(params, *a), obs, ref, o, w.act, w.sign)
                                    for o in random_orders]
        rand = rand_cache[ref_name]
        top_mag = res["top"][1][:, K_BAR - 1]
        rand_mag = np.stack([r[1][:, K_BAR - 1] for r in rand])  # (R, M)
        curves = {name: {"deletion": v[0].mean(0).tolist(), "insertion": v[2].mean(0).tolist()}
                  for name, v in res.items()}
        curves["random"] = {"deletion": np.mean([r[0] for r in rand], axis=(0, 1)).tolist(),
                            "insertion": np.mean([r[2] for r in rand], axis=(0, 1)).tolist()}
        out[ref_name] = {
            "curves": curves,
            "area": {name: {kind: float(np.mean(c[kind])) for kind in ("deletion", "insertion")}
                     for name, c in curves.items()},
            "k3_top_abs_change": float(top_mag.mean()),
            "k3_random_abs_change": float(rand_mag.mean()),
            "k3_ratio": float(top_mag.mean() / max(rand_mag.mean(), 1e-12)),
            "k3_beats_random": float(np.mean(top_mag[None] > rand_mag)),
            "k3_top_signed_removed": float(res["top"][0][:, K_BAR - 1].mean()),
            "k3_random_signed_removed": float(np.mean([r[0][:, K_BAR - 1] for r in rand])),
            "k3_signed_beats_random": float(np.mean(res["top"][0][None, :, K_BAR - 1] >
                                                    np.stack([r[0][:, K_BAR - 1] for r in rand]))),
        }
    return out, rand_cache


def single_deletion_effects(occlusion_fn, params, w: Windows) -> dict:
    """``s * (a(x) - a(x with feature i at the reference))`` (M, F) for each reference."""
    out = {}
    for ref_name, ref_all in w.references.items():
        occ = _chunked(lambda o, r: occlusion_fn(params, o, r), w.obs, ref_all)  # (B, 2, F)
        out[ref_name] = occ[w.win, w.act] * w.sign[:, None]
    return out


def direction_metrics(chosen: list[list[int]], effects: dict) -> dict:
    """Share of chosen features whose own deletion removes some of the explained direction."""
    from xuav_jax.sim import features

    m_idx = np.array([m for m, c in enumerate(chosen) for _ in c], int)
    f_idx = np.array([i for c in chosen for i in c], int)
    out = {"chosen_features": int(len(f_idx)), "explained_with_fewer_than_3": float(np.mean([len(c) < 3 for c in chosen]))}
    if len(f_idx) == 0:
        return out
    depth = f_idx < next(iter(effects.values())).shape[-1] - len(features.STATE_FEATURES)
    for ref_name, e in effects.items():
        v = e[m_idx, f_idx]
        out[ref_name] = {"agree": float(np.mean(v > 0)), "no_effect_below_1e-3": float(np.mean(np.abs(v) < 1e-3)),
                         "agree_depth_cells": float(np.mean(v[depth] > 0)) if depth.any() else None}
    return out


def chosen_features(attr_rows: np.ndarray, sign: np.ndarray) -> list[list[int]]:
    """The text's top-3 (sign rule) for each explained action."""
    from xuav_jax.explain.text import top_features

    return [top_features(a, int(s)) for a, s in zip(attr_rows, sign)]


def text_lines(w: Windows, attr_rows: np.ndarray, values: np.ndarray) -> list[str]:
    """The text line of each explained action; ``values`` (B, F) the windows' first steps."""
    from xuav_jax.explain.text import explanation_line
    from xuav_jax.sim import features

    return [explanation_line(features.ACTION_NAMES[a], c, row, values[b], w.layout)[0]
            for b, a, c, row in zip(w.win, w.act, w.cls, attr_rows)]


def vacant_share(chosen: list[list[int]], values: np.ndarray, win: np.ndarray) -> float:
    """Share of chosen features that are depth cells read as vacant."""
    from xuav_jax.explain.text import is_obstacle
    from xuav_jax.sim import features

    picks = [(b, i) for b, c in zip(win, chosen) for i in c]
    if not picks:
        return 0.0
    num_depth = values.shape[-1] - len(features.STATE_FEATURES)
    return float(np.mean([i < num_depth and not is_obstacle(values[b, i]) for b, i in picks]))


def noisy(obs: np.ndarray, scale: np.ndarray, rng: np.random.Generator, clip_depth: bool) -> np.ndarray:
    """``obs`` (B, W, F) plus N(0, scale^2) (scale (F,) or (B, F)); depth kept in [0, 1] if asked."""
    from xuav_jax.sim import features

    scale = np.asarray(scale, np.float32)
    scale = scale[:, None, :] if scale.ndim == 2 else scale
    x = obs + rng.standard_normal(obs.shape).astype(np.float32) * scale
    if clip_depth:
        depth = slice(0, obs.shape[-1] - len(features.STATE_FEATURES))
        x[..., depth] = np.clip(x[..., depth], 0.0, 1.0)
    return x


def jaccard(a: list[int], b: list[int]) -> float:
    """|a & b| / |a | b| (1 for two empty sets)."""
    sa, sb = set(a), set(b)
    return 1.0 if not (sa | sb) else len(sa & sb) / len(sa | sb)


def class_kept(actions_fn, params, w: Windows, mask: np.ndarray, fill: float | np.ndarray) -> np.ndarray:
    """Whether each explained action's class survives setting ``mask`` (M, F) to ``fill``."""
    from xuav_jax.explain import action_classes
    from xuav_jax.sim import features

    obs = w.obs[w.win]
    x = np.where(mask[:, None, :], fill, obs).astype(np.float32)
    acts = _chunked(lambda o: actions_fn(params, o), x)
    return np.array([action_classes(a)[features.ACTION_NAMES[i]] == c for a, i, c in zip(acts, w.act, w.cls)])


def xrl_bench(actions_fn, attribute, params, w: Windows, attr_all: np.ndarray, rng_seed: int) -> dict:
    """XRL-Bench's AIM, AUM, PGI, PGU (k = 3) and RIS for one method (see the module doc)."""
    rows = attr_all[w.win, w.act]
    order = np.argsort(-np.abs(rows), axis=1, kind="stable")
    most = np.zeros_like(rows, bool)
    least = np.zeros_like(rows, bool)
    np.put_along_axis(most, order[:, :K_BAR], True, axis=1)
    np.put_along_axis(least, order[:, -K_BAR:], True, axis=1)
    out = {"AIM": float(class_kept(actions_fn, params, w, most, 0.0).mean()),
           "AUM": float(class_kept(actions_fn, params, w, least, 0.0).mean())}
    obs = w.obs[w.win]
    base = _chunked(lambda o: actions_fn(params, o), obs).mean(axis=1)[np.arange(len(w.win)), w.act]
    rng = np.random.default_rng(rng_seed)
    std = w.feature_std[w.win]
    for name, mask in (("PGI", most), ("PGU", least)):
        x = noisy(obs, XRL_NOISE_STD * std * mask, rng, clip_depth=False)
        moved = _chunked(lambda o: actions_fn(params, o), x).mean(axis=1)[np.arange(len(w.win)), w.act]
        out[name] = float(np.mean(np.abs(moved - base)))
    x_all = noisy(w.obs, XRL_NOISE_STD * w.feature_std, rng, clip_depth=False)
    e2 = attribute(x_all)[w.win, w.act]
    x1, x2 = obs.reshape(len(obs), -1), x_all[w.win].reshape(len(obs), -1)
    num = np.linalg.norm((rows - e2) / np.clip(rows, 0.001, None), axis=1)
    den = np.linalg.norm((x1 - x2) / np.clip(x1, 0.001, None), axis=1)
    ris = num / den
    out["RIS_max"] = float(np.max(ris))
    out["RIS_median"] = float(np.median(ris))
    return out


def ceiling(params, w: Windows, max_actions: int, seed: int) -> dict:
    """The k = 3 deletion bar for the best triples found by exhaustive search (an upper bound).

    For up to ``max_actions`` explained actions every one of the C(F, 3) triples (3654 for 29 features) is
    deleted against both references; the best triple for a reference maximises the explained
    direction removed against it, the best for both the sum of the two, each normalised by its
    largest size.  Win rates are exact against a uniformly random triple (what random-3 draws).
    No attribution can do better than the per-reference best at its own reference.
    """
    import itertools

    import jax
    import jax.numpy as jnp

    from xuav_jax.sac import policy_apply

    triples = np.array(list(itertools.combinations(range(w.obs.shape[-1]), K_BAR)))
    masks = np.zeros((len(triples), w.obs.shape[-1]), bool)
    np.put_along_axis(masks, triples, True, axis=1)
    masks = jnp.asarray(masks)

    @jax.jit
    def effects(obs, ref, act, sign):
        a = policy_apply(params, jnp.where(masks[:, None, :], ref, obs[None])).mean(axis=1)[:, act]
        base = policy_apply(params, obs).mean(axis=0)[act]
        return sign * (base - a), jnp.abs(base - a)

    pick = np.random.default_rng(seed).permutation(len(w.win))[:max_actions]
    wins = {f"best_for_{p}": {r: [] for r in w.references} for p in ("mean", "vacant", "both")}
    sizes = {k: {r: [] for r in w.references} for k in wins}
    rand = {r: [] for r in w.references}
    for m in pick:
        b = w.win[m]
        eff = {r: tuple(map(np.asarray, effects(jnp.asarray(w.obs[b]), jnp.asarray(refs[b]), int(w.act[m]),
                                                 float(w.sign[m])))) for r, refs in w.references.items()}
        norm = sum(e[0] / max(np.abs(e[0]).max(), 1e-12) for e in eff.values())
        best = {"best_for_mean": np.argmax(eff["mean"][0]), "best_for_vacant": np.argmax(eff["vacant"][0]),
                "best_for_both": np.argmax(norm)}
        for k, t in best.items():
            for r, (_, mag) in eff.items():
                wins[k][r].append(np.mean(mag[t] > mag))
                sizes[k][r].append(mag[t])
        for r, (_, mag) in eff.items():
            rand[r].append(mag.mean())
    return {"explained_actions": int(len(pick)), "triples": int(len(triples)),
            **{k: {r: {"beats_random": float(np.mean(v[r])), "ratio": float(np.mean(sizes[k][r]) / np.mean(rand[r]))}
                   for r in v} for k, v in wins.items()}}


def randomised_params(params: dict, layers: tuple[str, ...], seed: int) -> dict:
    """``params`` with the actor's ``layers`` re-initialised (LeCun-normal kernels, zero biases)."""
    import jax
    import jax.numpy as jnp

    actor = jax.tree_util.tree_map(lambda a: a, params["actor"])
    inner = dict(actor["params"])
    key = jax.random.PRNGKey(seed)
    for i, name in enumerate(LAYERS):
        if name in layers:
            kernel = inner[name]["kernel"]
            k = jax.random.fold_in(key, i)
            inner[name] = {"kernel": jax.nn.initializers.lecun_normal()(k, kernel.shape, kernel.dtype),
                           "bias": jnp.zeros_like(inner[name]["bias"])}
    return {**params, "actor": {**actor, "params": inner}}


def spearman_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman correlation of each row pair of ``a``, ``b`` (M, F) (NaN for a constant row)."""
    from scipy.stats import rankdata

    ra, rb = rankdata(a, axis=1), rankdata(b, axis=1)
    ra, rb = ra - ra.mean(1, keepdims=True), rb - rb.mean(1, keepdims=True)
    den = np.sqrt((ra ** 2).sum(1) * (rb ** 2).sum(1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return (ra * rb).sum(1) / den


def randomisation_metrics(attribute_with, params, w: Windows, rows: np.ndarray) -> dict:
    """Spearman (|.| and signed) between trained and randomised attributions, per test."""
    tests = {"cascade_head": ("head",), "cascade_head_hidden_1": ("head", "hidden_1"),
             "cascade_full": LAYERS, "only_hidden_0": ("hidden_0",), "only_hidden_1": ("hidden_1",),
             "only_head": ("head",)}
    out = {}
    for i, (name, layers) in enumerate(tests.items()):
        if name == "only_head":  # the same re-initialisation as cascade_head
            out[name] = out["cascade_head"]
            continue
        rnd = attribute_with(randomised_params(params, layers, seed=100 + i))[w.win, w.act]
        same = [jaccard(a, b) for a, b in zip(chosen_features(rows, w.sign), chosen_features(rnd, w.sign))]
        out[name] = {"abs": float(np.nanmean(spearman_rows(np.abs(rows), np.abs(rnd)))),
                     "signed": float(np.nanmean(spearman_rows(rows, rnd))), "top3_jaccard": float(np.mean(same))}
    return out


def stability_metrics(attribute, w: Windows, rows: np.ndarray, lines: list[str], seed: int) -> dict:
    """Top-3 Jaccard and identical text under each noise level (same noise for every method)."""
    chosen = chosen_features(rows, w.sign)
    out = {}
    for level in NOISE_LEVELS:
        x = noisy(w.obs, level * w.feature_std, np.random.default_rng(seed + int(level * 1000)), clip_depth=True)
        rows2 = attribute(x)[w.win, w.act]
        chosen2 = chosen_features(rows2, w.sign)
        lines2 = text_lines(w, rows2, x[:, 0])
        out[f"{level:.0%}"] = {"jaccard": float(np.mean([jaccard(a, b) for a, b in zip(chosen, chosen2)])),
                               "same_set": float(np.mean([set(a) == set(b) for a, b in zip(chosen, chosen2)])),
                               "identical_text": float(np.mean([a == b for a, b in zip(lines, lines2)]))}
    return out


def _robust_ms(times: list[float], rounds: int = 5) -> dict:
    """Median ms over all calls, and the smallest of the ``rounds`` consecutive rounds' medians
    (other processes on a shared CPU only add time, so that is the nearest to an idle machine)."""
    t = np.asarray(times) * 1e3
    parts = np.array_split(t, min(rounds, len(t)))
    return {"median": float(np.median(t)), "best_round_median": float(min(np.median(p) for p in parts))}


def time_per_window(policy_fn, method: str, reference: np.ndarray, w: Windows, repeats: int) -> dict:
    """ms of one window's attribution and text (jitted, after warm-up; see :func:`_robust_ms`)."""
    from xuav_jax.explain import explain_window
    from xuav_jax.explain.attribution import make_attribution

    attribute = make_attribution(policy_fn, method, reference)
    times = []
    for i in range(repeats + 3):
        b = i % len(w.obs)
        t0 = time.perf_counter()
        explain_window(attribute, w.obs[b], w.actions[b], 0, WINDOW, layout=w.layout)
        times.append(time.perf_counter() - t0)
    return _robust_ms(times[3:])


def time_visual(w: Windows, rec_xy: dict, repeats: int, env_config=None) -> dict:
    """ms of the visual explanation (re-render, seeds, flood fill, colour, PNG) of a window, in
    the env of ``env_config`` (an ``EnvConfig``; its scene and layout are the recording's)."""
    from xuav_jax.explain.visual import Renderer, VisualConfig, save_png, segments, visual_rgb
    from xuav_jax.sim import features
    from xuav_jax.sim.env import EnvConfig, make_env

    scene = "suburban" if "suburban" in rec_xy else next(iter(rec_xy))
    env = make_env(dataclasses.replace(env_config or EnvConfig(), scene=scene, scene_seed=rec_xy[scene]["scene_seed"]))
    renderer = Renderer(env, VisualConfig())
    idx = np.flatnonzero(w.scene == scene)
    out = Path("runs") / "explanation_trust_visual.png"
    out.parent.mkdir(exist_ok=True)
    times = []
    for i in range(repeats + 3):
        b = idx[i % len(idx)]
        xy, yaw = rec_xy[scene]["xy"][w.start[b], w.episode[b]], rec_xy[scene]["yaw"][w.start[b], w.episode[b]]
        t0 = time.perf_counter()
        image = renderer(xy, yaw)
        nearest = list(np.argsort(-w.obs[b, 0, :w.layout.num_depth])[:3])  # three cells to flood-fill
        masks = segments(image, nearest, w.obs[b, 0], renderer.cfg, w.layout)
        save_png(visual_rgb(image, masks, layout=w.layout), out)
        times.append(time.perf_counter() - t0)
    return _robust_ms(times[3:])


# ------------------------------------------------------------------ bars, choice, report

def bar_values(r: dict) -> dict:
    """The numbers the bars are checked on: deletion the worse of the two references, direction
    the method's own reference (the worse of the two for the gradient)."""
    refs = list(r["deletion"])
    own = [r["attribution_reference"]] if r["attribution_reference"] else refs
    return {
        "deletion_ratio_k3": min(r["deletion"][k]["k3_ratio"] for k in refs),
        "beats_random_k3": min(r["deletion"][k]["k3_beats_random"] for k in refs),
        "direction_agreement": min(r["direction"][k]["agree"] for k in own) if refs[0] in r["direction"] else 0.0,
        "jaccard_1pct": r["stability"]["1%"]["jaccard"],
        "identical_text_1pct": r["stability"]["1%"]["identical_text"],
        "spearman_full_randomisation": r["randomisation"]["cascade_full"]["abs"],
        "ms_per_window": r["ms_per_window"],
        "ms_per_window_with_visual": r["ms_per_window_with_visual"],
    }


def check_bars(values: dict) -> dict:
    """``{bar: {"value", "bar", "pass", "short_by"}}``."""
    out = {}
    for name, (op, bar, _) in BARS.items():
        v = values[name]
        ok = v >= bar if op == ">=" else v <= bar
        out[name] = {"value": v, "bar": f"{op} {bar:g}", "pass": bool(ok),
                     "short_by": 0.0 if ok else float(abs(v - bar))}
    return out


def relative_shortfall(bars: dict) -> float:
    """Sum over the failed bars of how far each misses, as a fraction of the bar."""
    return float(sum(b["short_by"] / abs(BARS[name][1]) for name, b in bars.items() if not b["pass"]))


def choose_default(results: dict) -> str:
    """The configuration passing the most bars; among those, the one nearest to passing the rest
    (smallest :func:`relative_shortfall`), then the best worst-reference k = 3 ratio."""
    def key(name):
        bars = results[name]["bars"]
        return (sum(b["pass"] for b in bars.values()), -relative_shortfall(bars), bars["deletion_ratio_k3"]["value"])
    return max(results, key=key)


def config_names(methods: list[str]) -> list[tuple[str, str, str | None]]:
    """(label, method, attribution reference) of every configuration: a method with a
    reference once per reference, ``method@reference``."""
    from xuav_jax.explain.attribution import METHODS, REFERENCES

    out = []
    for m in methods:
        if METHODS[m].uses_reference:
            out += [(f"{m}@{r}", m, r) for r in REFERENCES]
        else:
            out.append((m, m, None))
    return out


def markdown(report: dict) -> str:
    """The tables: bars per configuration, then the benchmark details."""
    from xuav_jax.sim import features

    res = report["results"]
    head = ["method", "del. ratio k=3 (mean / vacant)", "beats random (mean / vacant)", "direction (mean / vacant)",
            "Jaccard 1% / 5%", "same text 1% / 5%", "Spearman full rand.", "ms / window (+visual)", "bars"]
    lines = [f"Explanation trust suite: {report['explained_actions']} explained actions in {report['windows']} windows "
             f"({', '.join(f'{k} {v}' for k, v in report['windows_per_scene'].items())}), policy "
             f"`{Path(report['policy']['checkpoint']).name}` ({report['policy']['checkpoint_sha256'][:12]}), "
             f"{report['device']}. Default chosen by the numbers: **{report['chosen_default']}** (the most bars "
             "passed, then the smallest summed shortfall as a fraction of each missed bar).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in res.items():
        d, s, dirn = r["deletion"], r["stability"], r["direction"]
        passed = sum(b["pass"] for b in r["bars"].values())
        row = [f"`{name}`",
               f"{d['mean']['k3_ratio']:.2f} / {d['vacant']['k3_ratio']:.2f}",
               f"{100 * d['mean']['k3_beats_random']:.0f}% / {100 * d['vacant']['k3_beats_random']:.0f}%",
               f"{100 * dirn['mean']['agree']:.0f}% / {100 * dirn['vacant']['agree']:.0f}%" if "mean" in dirn else "-",
               f"{s['1%']['jaccard']:.2f} / {s['5%']['jaccard']:.2f}",
               f"{100 * s['1%']['identical_text']:.0f}% / {100 * s['5%']['identical_text']:.0f}%",
               f"{r['randomisation']['cascade_full']['abs']:.2f}",
               f"{r['ms_per_window']:.2f} ({r['ms_per_window_with_visual']:.1f}); median {r['ms_per_window_median']:.2f}",
               f"{passed}/{len(BARS)}"]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Bars: " + "; ".join(f"{v[2]}" for v in BARS.values()) + ".", ""]
    c = report.get("ceiling")
    if c:
        lines += [f"Ceiling (not a method): the best triple by exhaustive search over all {c['triples']} triples, "
                  f"for {c['explained_actions']} explained actions, beats random-3 (mean / vacant deletion) in "
                  + "; ".join(f"{100 * c[k]['mean']['beats_random']:.0f}% / {100 * c[k]['vacant']['beats_random']:.0f}% "
                              f"(x{c[k]['mean']['ratio']:.2f} / x{c[k]['vacant']['ratio']:.2f}) when chosen for "
                              f"{k[len('best_for_'):]}" for k in ("best_for_mean", "best_for_vacant", "best_for_both"))
                  + ".", ""]
    lines += [
              "| method | signed k=3 ratio (mean / vacant) | signed beats random (mean / vacant) | del. area top / "
              "random / bottom (mean ref.) | ins. area top / random / bottom (mean ref.) | AIM | AUM | PGI | PGU | "
              "RIS max (median) | Spearman cascade head / +hidden_1 / full | per layer h0 / h1 / head | signed Spearman "
              "full | top-3 Jaccard full rand. | vacant picks |", "|" + "---|" * 15]
    for name, r in res.items():
        d = r["deletion"]
        a = d["mean"]["area"]
        x, rz = r["xrl_bench"], r["randomisation"]
        signed = {k: d[k]["k3_top_signed_removed"] / max(d[k]["k3_random_signed_removed"], 1e-12) for k in d}
        lines.append("| " + " | ".join([
            f"`{name}`",
            f"{signed['mean']:.1f} / {signed['vacant']:.1f}",
            f"{100 * d['mean']['k3_signed_beats_random']:.0f}% / {100 * d['vacant']['k3_signed_beats_random']:.0f}%",
            " / ".join(f"{a[o]['deletion']:.3f}" for o in ("top", "random", "bottom")),
            " / ".join(f"{a[o]['insertion']:.3f}" for o in ("top", "random", "bottom")),
            f"{x['AIM']:.2f}", f"{x['AUM']:.2f}", f"{x['PGI']:.3f}", f"{x['PGU']:.3f}",
            f"{x['RIS_max']:.3g} ({x['RIS_median']:.3g})",
            " / ".join(f"{rz[t]['abs']:.2f}" for t in ("cascade_head", "cascade_head_hidden_1", "cascade_full")),
            " / ".join(f"{rz[t]['abs']:.2f}" for t in ("only_hidden_0", "only_hidden_1", "only_head")),
            f"{rz['cascade_full']['signed']:.2f}", f"{rz['cascade_full']['top3_jaccard']:.2f}",
            f"{100 * r['vacant_picks']:.0f}%"]) + " |")
    lines += ["", "Signed: the explained direction removed, s * (a(x) - a(x with the 3 deleted)), instead of the "
              "magnitude of the change. "
              f"Deletion areas: mean over k = 1..{report.get('features', features.NUM_FEATURES)} of the explained "
              "direction removed (action units); "
              "AIM/AUM: share of classes unchanged with the 3 most/least |attribution| features zeroed (lower/higher "
              "is better); PGI/PGU: mean |action change| with them noised (higher/lower is better); RIS: lower is "
              "better.", ""]
    for name, r in res.items():
        failed = [f"{k} {b['value']:.3g} (bar {b['bar']}, short by {b['short_by']:.3g})"
                  for k, b in r["bars"].items() if not b["pass"]]
        lines.append(f"* `{name}`: " + ("every bar holds" if not failed else "fails " + "; ".join(failed)))
    return "\n".join(lines) + "\n"


def plot_curves(report: dict, kind: str, path: Path) -> None:
    """One panel per configuration: top / random / bottom ``kind`` curves for both references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = report["results"]
    n = len(res)
    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), sharex=True, sharey=True, squeeze=False)
    colours = {"top": "#d32f2f", "random": "#757575", "bottom": "#1565c0"}
    for ax, (name, r) in zip(axes.flat, res.items()):
        for ref, style in (("mean", "-"), ("vacant", "--")):
            for order, c in colours.items():
                curve = r["deletion"][ref]["curves"][order][kind]
                ax.plot(np.arange(1, len(curve) + 1), curve, style, color=c, lw=1.2,
                        label=f"{order}-k, {ref} ref." if ax is axes.flat[0] else None)
        ax.axvline(K_BAR, color="k", lw=0.5, ls=":")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("k features")
    what = "explained direction removed" if kind == "deletion" else "explained direction restored"
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{what}\n(action units)", fontsize=8)
    fig.legend(loc="lower right", fontsize=8, ncol=2)
    fig.suptitle(f"{kind} curves, {report['explained_actions']} explained actions (solid: mean reference, "
                 "dashed: vacant)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    save_figure(fig, path, dpi=100)
    plt.close(fig)


# ------------------------------------------------------------------ main

def build_parser() -> argparse.ArgumentParser:
    from xuav_jax import cli
    from xuav_jax.cli import OneLineParser
    from xuav_jax.config import Config
    from xuav_jax.explain.attribution import METHODS

    def count(lo):
        def parse(text):
            try:
                v = int(text)
            except ValueError:
                v = None
            if v is None or v < lo:
                raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}")
            return v
        return parse

    p = OneLineParser(prog="python -m xuav_jax.explain.trust", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES, help="scenes whose recordings are used")
    p.add_argument("--recordings", nargs="+", default=None, metavar="NPZ",
                   help="episodes.npz per scene, in --scenes order (default runs/eval/<scene>/episodes.npz)")
    p.add_argument("--checkpoint", default=None, help="policy .msgpack (default: the one the recordings name)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                   help=f"attribution methods ({', '.join(METHODS)}; default all)")
    p.add_argument("--windows-per-scene", type=cli.integer(1, MAX_WINDOWS_PER_SCENE, "--windows-per-scene"), default=750,
                   help=f"windows with an action taken per scene (1..{MAX_WINDOWS_PER_SCENE:,}: each re-flies its steps)")
    p.add_argument("--min-windows", type=count(1), default=1000, help="refuse to run on fewer windows in all")
    p.add_argument("--random-draws", type=count(1), default=8, help="random orders per explained action")
    p.add_argument("--timing-repeats", type=count(1), default=100, help="windows timed per method")
    p.add_argument("--no-visual", action="store_true", help="skip timing the visual (no scene build)")
    p.add_argument("--ceiling-actions", type=count(0), default=300,
                   help="explained actions for the exhaustive best-triple ceiling (0: skip)")
    p.add_argument("--seed", type=count(0), default=0, help="window sampling, random orders and noise")
    p.add_argument("--out-dir", default=str(RESULTS), help="where the JSON, PNGs and table go")
    p.add_argument("--tag", default="explanation_trust", help="file name stem of the outputs")
    cli.add_config_arguments(p, Config(), own={"env.scene": "--scenes", "env.scene_seed": "the recordings"})
    return p


def load_recordings(args) -> tuple[dict, str]:
    """``{scene: recording}`` and the checkpoint that flew them (the explain CLI's loader)."""
    from xuav_jax.eval import recording_for
    from xuav_jax.flight import recording

    if args.recordings is not None and len(args.recordings) != len(args.scenes):
        raise UsageError(f"--recordings needs one file per scene ({len(args.scenes)}), got {len(args.recordings)}")
    recs, checkpoint = {}, None
    for i, scene in enumerate(args.scenes):
        rec, _, checkpoint = recording_for(scene, args.recordings[i] if args.recordings else None, args.checkpoint or checkpoint,
                                           overrides=args.overrides)
        recs[scene] = {k: rec[k] for k in ("obs", "action", "length", "xy", "yaw")}
        recs[scene]["scene_seed"] = None if int(rec.get("scene_seed", -1)) < 0 else int(rec["scene_seed"])
        recs[scene]["layout"] = recording.layout(rec)
    return recs, checkpoint


def evaluate_config(label, method, ref_name, ctx) -> dict:
    """Every measurement of one configuration."""
    from xuav_jax.explain.attribution import make_batched_attribution

    w, params = ctx["windows"], ctx["params"]
    batched = make_batched_attribution(ctx["apply"], method)
    refs = w.references[ref_name or "mean"]

    def attribute_with(p, obs=None):
        return _chunked(lambda o, r: batched(p, o, r), w.obs if obs is None else obs, refs)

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
    r["bars"] = check_bars(bar_values(r))
    r["relative_shortfall"] = relative_shortfall(r["bars"])
    return r


def main(argv: list[str] | None = None) -> int:
    from xuav_jax import cli

    return cli.main(_run, build_parser(), argv)


def _run(args) -> int:
    from xuav_jax.explain.attribution import DEFAULT_METHOD, DEFAULT_REFERENCE, METHODS, make_batched_attribution

    from xuav_jax import cli
    from xuav_jax.config import Config

    env_config = cli.configured(args, Config()).env  # a bad override: before any work
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; valid: {', '.join(METHODS)}")
    out_dir = cli.writable_folder(Path(args.out_dir))  # checked now, made when the results are in
    recs, checkpoint = load_recordings(args)
    w = build_windows(recs, args.windows_per_scene, args.seed)
    if len(w.obs) < args.min_windows:
        raise UsageError(f"only {len(w.obs)} windows with a distinguishable action in the recordings, fewer than "
                         f"--min-windows {args.min_windows}: record more episodes (python -m xuav_jax.eval --episodes N)")
    import jax

    from xuav_jax.flight.policy import load as load_policy_fn
    from xuav_jax.sac import load_policy_params, policy_apply
    from xuav_jax.sim import features

    layout = env_config.camera.layout
    params, _ = load_policy_params(checkpoint, action_size=features.NUM_ACTIONS, layout=layout)
    policy_fn, desc = load_policy_fn("sac", checkpoint, layout)
    rng = np.random.default_rng(args.seed)
    m = len(w.win)
    ctx = {
        "windows": w, "params": params, "apply": policy_apply, "policy_fn": policy_fn, "seed": args.seed,
        "curves": make_curves(policy_apply), "actions": make_actions(policy_apply),
        "random_orders": np.stack([np.stack([rng.permutation(layout.num_features) for _ in range(m)])
                                   for _ in range(args.random_draws)]),
        "timing_repeats": args.timing_repeats,
        "visual_ms": ({"median": 0.0, "best_round_median": 0.0} if args.no_visual
                      else time_visual(w, recs, min(30, args.timing_repeats), env_config)),
    }
    occ = make_batched_attribution(policy_apply, "occlusion")
    ctx["effects"] = single_deletion_effects(occ, params, w)
    results = {}
    for label, method, ref_name in config_names(args.methods):
        t0 = time.perf_counter()
        results[label] = evaluate_config(label, method, ref_name, ctx)
        r = results[label]
        print(f"{label:32s} k=3 x{r['deletion']['mean']['k3_ratio']:.2f}/{r['deletion']['vacant']['k3_ratio']:.2f} "
              f"beats {100 * r['deletion']['mean']['k3_beats_random']:.0f}/{100 * r['deletion']['vacant']['k3_beats_random']:.0f}% "
              f"bars {sum(b['pass'] for b in r['bars'].values())}/{len(BARS)} ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    chosen = choose_default(results)
    code_default = DEFAULT_METHOD if not METHODS[DEFAULT_METHOD].uses_reference else f"{DEFAULT_METHOD}@{DEFAULT_REFERENCE}"
    report = {
        "command": cli.command("xuav_jax.explain.trust", args),
        "device": f"{jax.devices()[0].platform} ({platform.processor() or platform.machine()}, "
                  f"{__import__('os').cpu_count()} cores)",
        "policy": desc, "scenes": list(recs), "window": WINDOW, "windows": int(len(w.obs)),
        "windows_per_scene": {s: int(np.sum(w.scene == s)) for s in recs},
        "features": int(w.obs.shape[-1]), "explained_actions": int(m), "random_draws": args.random_draws, "seed": args.seed,
        "visual_ms": ctx["visual_ms"], "load_average": list(__import__("os").getloadavg()), "bars": {k: f"{v[0]} {v[1]:g}: {v[2]}" for k, v in BARS.items()},
        "chosen_default": chosen, "code_default": code_default,
        "ceiling": ceiling(params, w, args.ceiling_actions, args.seed) if args.ceiling_actions else None,
        "results": results,
    }
    stem = out_dir / args.tag
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot write to {out_dir}: {e.strerror}") from None
    cli.remove_stale_temps(stem.with_suffix(".json"), stem.with_suffix(".md"))
    atomic_write_bytes(stem.with_suffix(".json"), (json.dumps(report, indent=1) + "\n").encode())
    atomic_write_bytes(stem.with_suffix(".md"), markdown(report).encode())
    plot_curves(report, "deletion", out_dir / f"{args.tag}_deletion.png")
    plot_curves(report, "insertion", out_dir / f"{args.tag}_insertion.png")
    print(f"the numbers choose {chosen} ({sum(b['pass'] for b in results[chosen]['bars'].values())}/{len(BARS)} bars); "
          f"the code's default is {code_default}" + ("" if chosen == code_default else " (they differ)"))
    print(f"wrote {stem}.json, {stem}.md, {stem}_deletion.png, {stem}_insertion.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
