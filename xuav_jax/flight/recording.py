"""Evaluation recordings (``episodes.npz``): what ``eval`` writes and ``explain``/``report`` read.

Per step: ``xy`` (T + 1, N, 2), ``yaw`` (T + 1, N), ``obs`` (T, N, F), ``action`` (T, N, 2);
per episode: ``goal`` (N, 2), ``outcome`` (N,) (index into ``outcome_names``), ``length`` (N,);
and the provenance: ``scene``, ``scene_seed`` (-1 = the committed scene), ``seed``, ``policy``,
``checkpoint``, ``checkpoint_sha256``, ``grid_rows``, ``grid_cols`` (the depth grid, :func:`layout`;
a recording without them is of the 5 x 5 grid; ``F`` its feature count, 29 for 5 x 5).  Writes are atomic (a killed ``eval`` leaves the previous
file whole); :func:`read` checks everything and raises :class:`RecordingError` (one line) for
a file that is missing, truncated, not a recording, of other features than these, of a scene
kind this version does not have or a ``scene_seed`` outside -1 .. 2**32 - 1, or whose flights
hold a non-finite value, a feature outside the values it can take
(:meth:`~xuav_jax.sim.features.FeatureLayout.bounds`: a depth cell in [0, 1]), an action
outside [-1, 1] or an outcome that is not an index of ``outcome_names``.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from xuav_jax.errors import UserError
from xuav_jax.sim import features

PER_STEP = ("xy", "yaw", "obs", "action")
PER_EPISODE = ("goal", "outcome", "length")


class RecordingError(UserError):
    """A recording that cannot be read or does not fit (one-line message)."""


def layout(rec: dict) -> features.FeatureLayout:
    """The depth grid a recording's observations are of (5 x 5 when it names none)."""
    d = features.DEFAULT_LAYOUT
    return features.FeatureLayout(int(rec.get("grid_rows", d.rows)), int(rec.get("grid_cols", d.cols)))


def recording_mean(obs: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Mean (F,) float64 of the recorded features over every step of every episode (padding left
    out): the attribution reference ``mean`` of explanations of this recording.

    ``obs`` (T, N, F) time-major as ``python -m xuav_jax.eval`` writes it, ``length`` (N,).
    """
    valid = np.arange(obs.shape[0])[:, None] < np.asarray(length)[None, :]
    return np.asarray(obs, np.float64)[valid].mean(axis=0)


def check_layout(rec: dict, want: features.FeatureLayout, path) -> None:
    """``RecordingError`` unless the recording is of the ``want`` depth grid (the env's)."""
    have = layout(rec)
    if have != want:
        raise RecordingError(f"recording {path} is of a {have} depth grid but the environment has {want}: pass "
                             f"--set env.camera.grid_rows={have.rows} env.camera.grid_cols={have.cols}, or re-run "
                             "python -m xuav_jax.eval with this grid")


def write(path, rec: dict, **meta) -> None:
    """Write the arrays of :func:`xuav_jax.sim.rollout.run_episodes` (``record=True``) plus ``meta`` atomically."""
    from xuav_jax.files import atomic_write_bytes
    from xuav_jax.sim.env import OUTCOMES

    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        xy=rec["xy"].astype(np.float32), yaw=rec["yaw"].astype(np.float32),
        obs=rec["obs"].astype(np.float32), action=rec["action"].astype(np.float32),
        goal=rec["goal"].astype(np.float32), outcome=rec["outcome"].astype(np.int32),
        length=rec["length"].astype(np.int32), outcome_names=np.array(OUTCOMES),
        **{k: np.array(v) for k, v in meta.items()},
    )
    atomic_write_bytes(path, buf.getvalue())


def read(path) -> dict:
    """The recording at ``path`` as a dict of arrays; ``RecordingError`` unless it is whole and fits."""
    path = Path(path)
    try:
        exists = path.is_file()
    except OSError as e:  # a path no file system takes (longer than PATH_MAX)
        raise RecordingError(f"recording {str(path)[:60]}... cannot be read: {e.strerror}") from None
    if not exists:
        raise RecordingError(f"recording {path} does not exist; make one with python -m xuav_jax.eval")
    try:
        with np.load(path, allow_pickle=False) as z:
            rec = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        reason = "empty" if path.stat().st_size == 0 else type(e).__name__
        raise RecordingError(f"recording {path} is not a readable episodes.npz ({reason}); re-run python -m xuav_jax.eval") from None
    missing = [k for k in PER_STEP + PER_EPISODE if k not in rec]
    if missing:
        raise RecordingError(f"recording {path} has no {', '.join(missing)}; re-run python -m xuav_jax.eval")
    obs, n = rec["obs"], rec["outcome"].shape[0] if rec["outcome"].ndim == 1 else -1
    if n == 0 or obs.size == 0:
        raise RecordingError(f"recording {path} holds no episodes (no flight was recorded); re-run python -m xuav_jax.eval")
    try:
        grid = layout(rec)
    except (TypeError, ValueError):
        raise RecordingError(f"recording {path} has a grid_rows or grid_cols that is not a number; re-run python -m xuav_jax.eval") from None
    shapes_ok = (
        obs.ndim == 3 and obs.shape[2] == grid.num_features and n == obs.shape[1]
        and rec["action"].shape == obs.shape[:2] + (features.NUM_ACTIONS,)
        and rec["xy"].shape == (obs.shape[0] + 1, n, 2) and rec["yaw"].shape == (obs.shape[0] + 1, n)
        and rec["goal"].shape == (n, 2) and rec["length"].shape == (n,)
        and bool(np.all((rec["length"] >= 1) & (rec["length"] <= obs.shape[0])))
    )
    if not shapes_ok:
        what = f"{obs.shape[-1]}-feature observations" if obs.ndim == 3 else "arrays of the wrong shape"
        raise RecordingError(f"recording {path} does not fit this version ({what}; expected {grid.num_features} "
                             f"features per step of its {grid} depth grid); re-run python -m xuav_jax.eval")
    _check_values(path, rec, grid)
    _check_scene(path, rec)
    return rec


def _check_scene(path: Path, rec: dict) -> None:
    """``RecordingError`` unless the recorded ``scene`` is a scene kind and ``scene_seed`` is -1 (the
    committed scene) or a layout seed (``EnvConfig.scene_seed``'s bounds)."""
    from xuav_jax.scenes.layout import SCENE_KINDS
    from xuav_jax.sim.env import MAX_SCENE_SEED

    scene = rec.get("scene", np.array("suburban"))
    if scene.shape != () or str(scene) not in SCENE_KINDS:
        raise RecordingError(f"recording {path} is of scene {str(scene)[:40]!r}, not one of {', '.join(SCENE_KINDS)}; "
                             "re-run python -m xuav_jax.eval")
    seed = rec.get("scene_seed", np.array(-1))
    if seed.shape != () or not np.issubdtype(seed.dtype, np.integer) or not -1 <= int(seed) <= MAX_SCENE_SEED:
        raise RecordingError(f"recording {path} has scene_seed {str(seed)[:40]}, not -1 (the committed scene) or a "
                             f"layout seed in [0, {MAX_SCENE_SEED}]; re-run python -m xuav_jax.eval")


def _check_values(path: Path, rec: dict, grid: features.FeatureLayout) -> None:
    """``RecordingError`` unless every recorded value of every flight's steps is finite, every
    feature within ``grid``'s bounds, every action in [-1, 1] and every outcome an index into
    ``outcome_names``."""
    for name in ("outcome", "length"):
        if not np.issubdtype(rec[name].dtype, np.integer):
            raise RecordingError(f"recording {path} has {rec[name].dtype} {name}s, not integers; re-run python -m xuav_jax.eval")
    if "outcome_names" in rec:
        names = [str(n) for n in np.atleast_1d(rec["outcome_names"])]
    else:
        from xuav_jax.sim.env import OUTCOMES

        names = list(OUTCOMES)
    bad = np.flatnonzero((rec["outcome"] < 0) | (rec["outcome"] >= len(names)))
    if bad.size:
        k = int(bad[0])
        raise RecordingError(f"recording {path} has outcome {int(rec['outcome'][k])} for episode {k}, not an index of "
                             f"its {len(names)} outcomes ({', '.join(names)}); re-run python -m xuav_jax.eval")
    steps = rec["obs"].shape[0]
    flying = np.arange(steps)[:, None] < rec["length"][None, :]  # (T, N): the steps each flight has
    posed = np.arange(steps + 1)[:, None] <= rec["length"][None, :]  # (T + 1, N): its poses
    for name, mask in (("obs", flying), ("action", flying), ("xy", posed), ("yaw", posed),
                       ("goal", np.ones(rec["goal"].shape[:1], bool))):
        a = np.asarray(rec[name])
        if a.dtype.kind not in "iuf":  # strings, bools, complex numbers: not what eval writes
            raise RecordingError(f"recording {path} has {a.dtype} {name}, not real numbers; re-run python -m xuav_jax.eval")
        finite = np.isfinite(a).reshape(a.shape[:mask.ndim] + (-1,)).all(-1) | ~mask
        if not finite.all():
            where = np.argwhere(~finite)[0]
            at = f"episode {where[0]}" if mask.ndim == 1 else f"episode {where[1]}, step {where[0]}"
            raise RecordingError(f"recording {path} has non-finite {name} ({at}); re-run python -m xuav_jax.eval")
    one = np.ones(features.NUM_ACTIONS)
    for name, (low, high), names in (("obs", grid.bounds(), grid.names), ("action", (-one, one), features.ACTION_NAMES)):
        a = rec[name]
        outside = ((a < low) | (a > high)) & flying[..., None]  # (T, N, F): past a flight's end is padding
        if outside.any():
            t, k, i = np.argwhere(outside)[0]
            raise RecordingError(f"recording {path} has {name} {names[i]} {float(a[t, k, i]):.6g} at episode {k}, step {t}, "
                                 f"outside the [{low[i]:g}, {high[i]:g}] it can take; re-run python -m xuav_jax.eval")
