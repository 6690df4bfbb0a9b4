"""The trust suite's measurements of one attribution method (:mod:`xuav_jax.explain.trust`):
deletion / insertion, direction, XRL-Bench, the best-triple ceiling, parameter randomisation and
stability; every function takes the explained windows (:class:`Windows`) and attributions of
their explained actions (M, F)."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import rankdata

from xuav_jax.explain import action_classes
from xuav_jax.explain.classes import HELD
from xuav_jax.explain.text import explanation_line, held_line, held_sign, is_obstacle, top_features
from xuav_jax.explain.trust.windows import K_BAR, LAYERS, NOISE_LEVELS, XRL_NOISE_STD, Windows, chunked
from xuav_jax.sac import policy_apply
from xuav_jax.sim import features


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
        res = {name: chunked(lambda *a: curves_fn(params, *a), obs, ref, o, w.act, w.sign)
               for name, o in orders.items()}
        if ref_name not in rand_cache:
            rand_cache[ref_name] = [chunked(lambda *a: curves_fn(params, *a), obs, ref, o, w.act, w.sign)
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
        occ = chunked(lambda o, r: occlusion_fn(params, o, r), w.obs, ref_all)  # (B, 2, F)
        out[ref_name] = occ[w.win, w.act] * w.sign[:, None]
    return out


def direction_metrics(chosen: list[list[int]], effects: dict) -> dict:
    """Share of chosen features whose own deletion removes some of the explained direction."""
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
    return [top_features(a, int(s)) for a, s in zip(attr_rows, sign)]


def text_lines(w: Windows, attr_rows: np.ndarray, values: np.ndarray) -> list[str]:
    """The text line of each explained action (a held one's by :func:`held_line`); ``values`` (B, F)
    the windows' first steps."""
    return [(held_line(features.ACTION_NAMES[a], row, values[b], w.layout)[0] if c == HELD else
             explanation_line(features.ACTION_NAMES[a], c, row, values[b], w.layout)[0])
            for b, a, c, row in zip(w.win, w.act, w.cls, attr_rows)]


def vacant_share(chosen: list[list[int]], values: np.ndarray, win: np.ndarray) -> float:
    """Share of chosen features that are depth cells read as vacant."""
    picks = [(b, i) for b, c in zip(win, chosen) for i in c]
    if not picks:
        return 0.0
    num_depth = values.shape[-1] - len(features.STATE_FEATURES)
    return float(np.mean([i < num_depth and not is_obstacle(values[b, i]) for b, i in picks]))


def noisy(obs: np.ndarray, scale: np.ndarray, rng: np.random.Generator, clip_depth: bool) -> np.ndarray:
    """``obs`` (B, W, F) plus N(0, scale^2) (scale (F,) or (B, F)); depth kept in [0, 1] if asked."""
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
    obs = w.obs[w.win]
    x = np.where(mask[:, None, :], fill, obs).astype(np.float32)
    acts = chunked(lambda o: actions_fn(params, o), x)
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
    base = chunked(lambda o: actions_fn(params, o), obs).mean(axis=1)[np.arange(len(w.win)), w.act]
    rng = np.random.default_rng(rng_seed)
    std = w.feature_std[w.win]
    for name, mask in (("PGI", most), ("PGU", least)):
        x = noisy(obs, XRL_NOISE_STD * std * mask, rng, clip_depth=False)
        moved = chunked(lambda o: actions_fn(params, o), x).mean(axis=1)[np.arange(len(w.win)), w.act]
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


# ------------------------------------------------------------------ steady windows

def held_signs(attr_rows: np.ndarray) -> np.ndarray:
    """The direction each held action is held in (M,): :func:`xuav_jax.explain.text.held_sign` of its row."""
    return np.array([held_sign(r) for r in attr_rows], np.float32)


def held_chosen(attr_rows: np.ndarray) -> list[list[int]]:
    """The features a held action's line names (its top 3 in its held direction), per row (M, F)."""
    return [top_features(r, held_sign(r)) for r in attr_rows]


def steady_metrics(curves_fn, params, w: Windows, attr_rows: np.ndarray, random_orders: np.ndarray, attribute,
                   seed: int, random_curves: dict | None = None) -> tuple[dict, dict]:
    """The held actions' explanations: the k = 3 deletion bar against random features (both
    references; the direction is each action's held direction) and stability under 1% noise.

    ``w`` the steady windows (:func:`xuav_jax.explain.trust.windows.build_windows` with ``steady``),
    ``attr_rows`` (M, F) their held actions' attributions, ``random_orders`` (R, M, F),
    ``attribute(obs (B, W, F)) -> (B, 2, F)`` the method.  Returns (metrics, random curves) so
    the random curves are computed once for all methods (with direction +1, then signed).
    """
    signed = w.with_sign(held_signs(attr_rows))
    unsigned = random_curves
    if unsigned is None:  # the random orders' curves with direction +1: the same for every method
        _, unsigned = deletion_metrics(curves_fn, params, w.with_sign(np.ones(len(w.win))), attr_rows, random_orders)
    s = signed.sign[:, None]
    cache = {ref: [(s * a, b, s * c) for a, b, c in curves] for ref, curves in unsigned.items()}
    deletion, _ = deletion_metrics(curves_fn, params, signed, attr_rows, random_orders, cache)
    out = {"held_actions": int(len(w.win)), "windows": int(len(w.obs)),
           "deletion": {ref: {k: v for k, v in d.items() if k.startswith("k3_")} | {"area": d["area"]}
                        for ref, d in deletion.items()}}
    chosen = held_chosen(attr_rows)
    lines = text_lines(w, attr_rows, w.obs[:, 0])
    level = NOISE_LEVELS[0]
    x = noisy(w.obs, level * w.feature_std, np.random.default_rng(seed + int(level * 1000)), clip_depth=True)
    rows2 = attribute(x)[w.win, w.act]
    chosen2 = held_chosen(rows2)
    lines2 = text_lines(w, rows2, x[:, 0])
    out[f"stability_{level:.0%}"] = {"jaccard": float(np.mean([jaccard(a, b) for a, b in zip(chosen, chosen2)])),
                                    "identical_text": float(np.mean([a == b for a, b in zip(lines, lines2)]))}
    out["vacant_picks"] = vacant_share(chosen, w.obs[:, 0], w.win)
    out["example_text"] = lines[:5]
    return out, unsigned
