"""The recordings explanations read, and the policy that flew them (``explain``, ``report`` and
the trust suite share this).

:func:`find` looks up a scene's evaluation recording and the policy file to explain it with, and
says why it cannot be used as it is (missing, or flown by other weights); an explicit recording
that does not match is an error (its flights cannot be reproduced here).  Nothing here prints or
flies: the commands re-make a default recording (:func:`xuav_jax.eval.recording_for`).
:func:`parse_reference` reads an attribution reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from xuav_jax.errors import UsageError
from xuav_jax.explain.attribution import REFERENCES
from xuav_jax.flight.recording import RecordingError, check_layout
from xuav_jax.flight.recording import layout as recorded_layout
from xuav_jax.sim.features import DEFAULT_LAYOUT, FeatureLayout

DEFAULT_FOLDER = Path("runs") / "eval"
"""default recordings: ``runs/eval/<scene>/episodes.npz`` (what ``python -m xuav_jax.eval`` writes)"""


def parse_reference(text: str, rec: dict | None, layout: FeatureLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """A reference: a name of :data:`REFERENCES` (of ``rec``; without a recording its mean is
    zeros) or ``layout.num_features`` comma-separated numbers (29 for 5 x 5) -> (F,)."""
    from xuav_jax.explain.attribution import recording_mean, reference_vector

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
    from xuav_jax.flight import recording

    rec = recording.read(path)
    if str(rec.get("policy", "sac")) != "sac":
        raise RecordingError(f"recording {path} is of the {rec['policy']} policy; explanations need the SAC policy")
    return rec


def _checkpoint(checkpoint: str | None, rec: dict | None) -> str:
    """The policy to explain with: ``checkpoint``, else the one the recording names (a portable
    name, found by :func:`xuav_jax.files.locate`), else the shipped one."""
    from xuav_jax.flight.policy import default_policy

    from xuav_jax.files import locate

    named = locate(str(rec.get("checkpoint", ""))) if rec and str(rec.get("checkpoint", "")) else None
    return checkpoint or (str(named) if named is not None and named.is_file() else str(default_policy()))


def _flown_by(rec: dict, checkpoint: str) -> bool:
    """Whether the recording's actions came from these weights (its SHA-256 matches the file's)."""
    from xuav_jax.flight.policy import digest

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
