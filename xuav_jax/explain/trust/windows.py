"""The trust suite's data: the explained windows of the recordings, their references, and the
jitted policy calls every measurement shares (:mod:`xuav_jax.explain.trust`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.errors import UsageError
from xuav_jax.explain import distinguishable_windows, steady_windows
from xuav_jax.explain.attribution import REFERENCES, reference_vector
from xuav_jax.explain.classes import HELD, NONE, paper_classes, sign_of, window_classes
from xuav_jax.explain.sources import recording_for
from xuav_jax.flight import recording
from xuav_jax.flight.recording import recording_mean
from xuav_jax.sim import features
from xuav_jax.sim.env import EnvConfig

RESULTS = Path("results")  # the project's record (the README cites it); relative to where it runs
SCENES = ("suburban", "urban")
WINDOW = 5
K_BAR = 3
NOISE_LEVELS = (0.01, 0.05)
XRL_NOISE_STD = 0.5  # XRL-Bench's get_normal_perturbed_inputs: N(0, (0.5 * feature std)^2)
CHUNK = 128  # windows per jitted call
LAYERS = ("hidden_0", "hidden_1", "head")


@dataclasses.dataclass
class Windows:
    """The explained windows and actions of the suite (B windows, M explained actions).

    For the paper's windows ``sign`` is the explained direction of the Fig. 2 class; for steady
    windows (``cls`` :data:`xuav_jax.explain.classes.HELD`) it is 0 here and read from each
    method's attribution (:func:`xuav_jax.explain.text.held_sign`) when it is measured."""

    obs: np.ndarray  # (B, W, F)
    actions: np.ndarray  # (B, W, 2) recorded
    scene: np.ndarray  # (B,) scene name
    episode: np.ndarray  # (B,)
    start: np.ndarray  # (B,)
    references: dict  # name -> (B, F): the window's scene's reference
    feature_std: np.ndarray  # (B, F): the scene recording's standard deviation
    win: np.ndarray  # (M,) window of each explained action
    act: np.ndarray  # (M,) action index
    sign: np.ndarray  # (M,) +1 / -1 (0 for a held action)
    cls: list  # (M,) Fig. 2 class, or Held
    layout: object = None  # the recordings' depth grid (xuav_jax.sim.features.FeatureLayout)

    def with_sign(self, sign: np.ndarray) -> "Windows":
        """The same windows with the explained directions ``sign`` (M,)."""
        return dataclasses.replace(self, sign=np.asarray(sign, np.float32))


def scene_windows(rec: dict, rng: np.random.Generator, per_scene: int, steady: bool = False) -> list[tuple[int, int]]:
    """(episode, start) of up to ``per_scene`` random non-overlapping windows the paper explains
    (``steady``: steady windows instead, :func:`xuav_jax.explain.steady_windows`)."""
    pick = steady_windows if steady else distinguishable_windows
    found = []
    for k in range(rec["obs"].shape[1]):
        n = int(rec["length"][k])
        found += [(k, w) for w in pick(rec["action"][:n, k], WINDOW, step=WINDOW)]
    if len(found) > per_scene:
        keep = np.sort(rng.choice(len(found), per_scene, replace=False))
        found = [found[i] for i in keep]
    return found


def build_windows(recordings: dict, per_scene: int, seed: int, steady: bool = False) -> Windows:
    """Windows of every scene's recording, their references and explained actions (the
    recordings are of one depth grid: their ``layout``, 5 x 5 where they name none).  The paper's
    windows and their actions with a Fig. 2 class, or (``steady``) steady windows and their held
    actions."""
    rng = np.random.default_rng(seed + (1 if steady else 0))
    obs, acts, scene, episode, start, std = [], [], [], [], [], []
    refs = {name: [] for name in REFERENCES}
    for name, rec in recordings.items():
        mean = recording_mean(rec["obs"], rec["length"])
        valid = np.arange(rec["obs"].shape[0])[:, None] < rec["length"][None, :]
        sd = rec["obs"][valid].std(axis=0)
        for k, w in scene_windows(rec, rng, per_scene, steady):
            obs.append(rec["obs"][w:w + WINDOW, k])
            acts.append(rec["action"][w:w + WINDOW, k])
            scene.append(name), episode.append(k), start.append(w), std.append(sd)
            for r in REFERENCES:
                refs[r].append(reference_vector(r, mean))
    win, act, sign, cls = [], [], [], []
    for b, a in enumerate(acts):
        classes = window_classes(a) if steady else paper_classes(a)
        for i, c in enumerate(classes.values()):
            if (c == HELD) if steady else (c != NONE):
                win.append(b), act.append(i), sign.append(sign_of(c)), cls.append(c)
    assert not acts or features.ACTION_NAMES == tuple(paper_classes(acts[0]))
    f = next(iter(recordings.values()))["obs"].shape[-1]
    return Windows(np.asarray(obs, np.float32).reshape(-1, WINDOW, f), np.asarray(acts, np.float32).reshape(-1, WINDOW, 2),
                   np.asarray(scene), np.asarray(episode, int), np.asarray(start, int),
                   {r: np.asarray(v, np.float32).reshape(-1, f) for r, v in refs.items()},
                   np.asarray(std, np.float32).reshape(-1, f), np.asarray(win, int), np.asarray(act, int),
                   np.asarray(sign, np.float32), cls, next(iter(recordings.values())).get("layout", features.DEFAULT_LAYOUT))


def load_recordings(scenes: list[str], recordings: list[str] | None = None, checkpoint: str | None = None,
                    env_config: EnvConfig = EnvConfig(), notify: Callable[[str], None] | None = None) -> tuple[dict, str]:
    """``{scene: recording}`` and the checkpoint that flew them (:func:`xuav_jax.explain.sources.recording_for`:
    a default recording that is missing or stale is flown again; ``notify`` hears why)."""
    if recordings is not None and len(recordings) != len(scenes):
        raise UsageError(f"--recordings needs one file per scene ({len(scenes)}), got {len(recordings)}")
    recs = {}
    for i, scene in enumerate(scenes):
        config = dataclasses.replace(env_config, scene=scene, scene_seed=None)
        rec, _, checkpoint = recording_for(config, recordings[i] if recordings else None, checkpoint, notify=notify)
        recs[scene] = {k: rec[k] for k in ("obs", "action", "length", "xy", "yaw")}
        recs[scene]["scene_seed"] = None if int(rec.get("scene_seed", -1)) < 0 else int(rec["scene_seed"])
        recs[scene]["layout"] = recording.layout(rec)
    return recs, checkpoint


# ------------------------------------------------------------------ jitted pieces

def chunked(fn, *arrays, chunk: int = CHUNK):
    """``fn`` over leading-axis chunks of ``arrays``, outputs concatenated (numpy)."""
    n = len(arrays[0])
    outs = [fn(*(a[i:i + chunk] for a in arrays)) for i in range(0, n, chunk)]
    if isinstance(outs[0], tuple):
        return tuple(np.concatenate([np.asarray(o[j]) for o in outs]) for j in range(len(outs[0])))
    return np.concatenate([np.asarray(o) for o in outs])


_chunked = chunked  # the name experiments/window_ablation.py calls


def make_curves(apply_fn):
    """Jitted ``(params, obs (m, W, F), ref (m, F), order (m, F), act (m,), sign (m,))`` ->
    deletion signed, deletion magnitude and insertion signed, each (m, F) for k = 1..F."""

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
    return jax.jit(apply_fn)
