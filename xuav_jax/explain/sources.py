"""The recordings explanations read, and the policy that flew them (``explain``, ``report`` and
the trust suite share this).

:func:`find` looks up a scene's evaluation recording and the policy file to explain it with, and
says why it cannot be used as it is (missing, or flown by other weights); an explicit recording
that does not match is an error (its flights cannot be reproduced here).  :func:`recording_for`
flies the default recording again when it cannot be used (the same seed, hence the same
flights).  Nothing here prints: a ``notify`` callable hears why a flight is needed before it
starts.  :func:`parse_reference` reads an attribution reference.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from xuav_jax.errors import UsageError
from xuav_jax.explain.attribution import REFERENCES, reference_vector
from xuav_jax.files import locate, remove_stale_temps, writable_folder
from xuav_jax.flight import recording as recordings
from xuav_jax.flight.policy import default_policy, digest
from xuav_jax.flight.recording import RecordingError, check_layout, recording_mean
from xuav_jax.flight.recording import layout as recorded_layout
from xuav_jax.flight.table import evaluate
from xuav_jax.sim.env import EnvConfig
from xuav_jax.sim.features import DEFAULT_LAYOUT, FeatureLayout

DEFAULT_FOLDER = Path("runs") / "eval"
"""default recordings: ``runs/eval/<scene>/episodes.npz`` (what ``python -m xuav_jax.eval`` writes)"""


def parse_reference(text: str, rec: dict | None, layout: FeatureLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """A reference: a name of :data:`REFERENCES` (of ``rec``; without a recording its mean is
    zeros) or ``layout.num_features`` comma-separated numbers (29 for 5 x 5) -> (F,)."""
    value = text
    if text not in REFERENCES:
        try:
            value = [float(v) for v in text.split(",")]
        except ValueError:
            raise UsageError(f"--reference must be {' or '.join(REFERENCES)} or {layout.num_features} comma-separated "
                             f"numbers, got {text!r}") from None
    try:
        mean = recording_mean(rec["obs"], rec["length"]) if rec is not None else np.zeros(layout.num_features)
        return reference_vector(value, mean, layout)
    except ValueError as e:
        raise UsageError(f"--reference: {e}") from None


def _read(path: Path) -> dict:
    rec = recordings.read(path)
    if str(rec.get("policy", "sac")) != "sac":
        raise RecordingError(f"recording {path} is of the {rec['policy']} policy; explanations need the SAC policy")
    return rec


def _checkpoint(checkpoint: str | None, rec: dict | None) -> str:
    """The policy to explain with: ``checkpoint``, else the one the recording names (a portable
    name, found by :func:`xuav_jax.files.locate`), else the shipped one."""
    named = locate(str(rec.get("checkpoint", ""))) if rec and str(rec.get("checkpoint", "")) else None
    return checkpoint or (str(named) if named is not None and named.is_file() else str(default_policy()))


def _flown_by(rec: dict, checkpoint: str) -> bool:
    """Whether the recording's actions came from these weights (its SHA-256 matches the file's)."""
    return Path(checkpoint).exists() and str(rec.get("checkpoint_sha256", "")) == digest(checkpoint)


def default_path(scene: str) -> Path:
    """Where ``python -m xuav_jax.eval --scene <scene>`` writes its recording by default."""
    return DEFAULT_FOLDER / scene / "episodes.npz"


def find(scene: str, recording: str | None = None, checkpoint: str | None = None,
         layout: FeatureLayout = DEFAULT_LAYOUT) -> tuple[dict | None, Path, str, str]:
    """``(recording or None, its path, the policy file to explain it with, why it must be re-flown)``.

    The reason is "" when the recording can be used, else "missing", "other grid" (its depth grid
    is not ``layout``, the env's) or "other weights" (only for the default recording; an explicit
    one that is missing or does not match raises)."""
    if checkpoint and not Path(checkpoint).exists():
        raise UsageError(f"checkpoint {checkpoint} does not exist")
    path = Path(recording) if recording else default_path(scene)
    if not path.exists():
        if recording:
            raise RecordingError(f"recording {path} does not exist")
        return None, path, _checkpoint(checkpoint, None), "missing"
    rec = _read(path)
    chosen = _checkpoint(checkpoint, rec)
    if recorded_layout(rec) != layout:
        if recording:
            check_layout(rec, layout, path)
        return rec, path, chosen, "other grid"
    if not _flown_by(rec, chosen):
        if recording:
            raise RecordingError(f"recording {path} was not flown by the weights in {chosen}; "
                                 "re-run python -m xuav_jax.eval with them, or pass the --checkpoint that flew it")
        return rec, path, chosen, "other weights"
    return rec, path, chosen, ""


def read(path: Path) -> dict:
    """A recording explanations can read (of the SAC policy); ``RecordingError`` otherwise."""
    return _read(path)


def _reason(why: str, path: Path, layout: FeatureLayout, chosen: str) -> str:
    return {"missing": f"no recording at {path}",
            "other grid": f"the recording at {path} is of another depth grid than {layout}"
            }.get(why, f"the recording at {path} was flown by other weights than {chosen}")


def _policy_to_fly(why: str, checkpoint: str | None, chosen: str) -> str | None:
    """The weights a re-flown recording flies: the ones asked for, else for another grid the
    shipped ones (the recording's own flew that other grid), else the chosen ones."""
    if why == "other grid":
        return checkpoint or str(default_policy())
    return chosen if why != "missing" else checkpoint


def recording_for(config: EnvConfig, recording: str | None = None, checkpoint: str | None = None, episodes: int = 100,
                  seed: int = 0, notify: Callable[[str], None] | None = None,
                  episode: int | None = None) -> tuple[dict, Path, str]:
    """``(recording, its path, the policy file to explain it with)`` of ``config``'s scene (the env
    every flight flies): the default recording (``runs/eval/<scene>/episodes.npz``) is flown again,
    same seed and same flights, when it is missing or was flown by other weights than the policy
    that will explain it (:func:`find`); ``notify`` hears why first.  ``episode``: the episode the
    caller will read, ``UsageError`` unless the recording holds it (checked before a flight)."""
    path_folder = (Path(recording) if recording else default_path(config.scene)).parent
    rec, path, chosen, why = find(config.scene, recording, checkpoint, config.camera.layout)
    if not why:
        n = rec["obs"].shape[1]
        if episode is not None and not 0 <= episode < n:
            raise UsageError(f"episode {episode} is not in {path} (episodes 0..{n - 1})")
        return rec, path, chosen
    if episode is not None and not 0 <= episode < episodes:  # before the flight, not after it
        raise UsageError(f"episode {episode} is not in the {episodes} episodes the evaluation would fly "
                         f"({_reason(why, path, config.camera.layout, chosen)}): pass an episode in 0..{episodes - 1}, "
                         f"or --episodes {episode + 1} or more")
    writable_folder(path_folder)  # before the evaluation is flown
    if notify is not None:
        notify(f"{_reason(why, path, config.camera.layout, chosen)}: re-running the evaluation ({episodes} episodes, "
               f"seed {seed}) ...")
    remove_stale_temps(path)
    flown = _policy_to_fly(why, checkpoint, chosen)
    evaluate(config, episodes, seed, "sac", flown, path.parent, quiet=True, plot=False)
    return read(path), path, flown or str(default_policy())
