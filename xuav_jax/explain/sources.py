"""The recordings explanations read, and the policy that flew them (``explain`` and ``report`` share this).

:func:`load` returns a scene's evaluation recording and the policy file to explain it with;
the default recording (``runs/eval/<scene>/episodes.npz``) is re-made, same seed and same
flights, when it is missing or was flown by other weights than the policy that will explain
it, while an explicit recording that does not match is an error (its flights cannot be
reproduced here).  :func:`parse_reference` reads an attribution reference.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from xuav_jax.cli import UsageError, writable_folder
from xuav_jax.explain.attribution import REFERENCES


def parse_reference(text: str, rec: dict) -> np.ndarray:
    """A reference: a name of :data:`REFERENCES` (of ``rec``) or 29 comma-separated numbers -> (29,)."""
    from xuav_jax.explain.attribution import recording_mean, reference_vector

    value = text
    if text not in REFERENCES:
        try:
            value = [float(v) for v in text.split(",")]
        except ValueError:
            raise UsageError(f"--reference must be {' or '.join(REFERENCES)} or 29 comma-separated numbers, "
                             f"got {text!r}") from None
    try:
        return reference_vector(value, recording_mean(rec["obs"], rec["length"]))
    except ValueError as e:
        raise UsageError(f"--reference: {e}") from None


def _simulate(scene: str, episodes: int, seed: int, overrides, path: Path, checkpoint: str | None) -> None:
    from xuav_jax import cli, tree
    from xuav_jax.config import Config
    from xuav_jax.flight.table import evaluate
    from xuav_jax.sim.env import EnvConfig

    config = tree.apply(Config(env=EnvConfig(scene=scene)), overrides, allowed=("env.",)).env
    cli.remove_stale_temps(path)
    evaluate(config, episodes, seed, "sac", checkpoint, path.parent, quiet=True, plot=False)


def _read(path: Path) -> dict:
    from xuav_jax.flight import recording

    rec = recording.read(path)
    if str(rec.get("policy", "sac")) != "sac":
        raise UsageError(f"recording {path} is of the {rec['policy']} policy; explanations need the SAC policy")
    return rec


def _checkpoint(checkpoint: str | None, rec: dict | None) -> str:
    """The policy to explain with: ``checkpoint``, else the one the recording names, else the shipped one."""
    from xuav_jax.flight.policy import default_policy

    named = str(rec.get("checkpoint", "")) if rec else ""
    return checkpoint or (named if named and Path(named).exists() else str(default_policy()))


def _flown_by(rec: dict, checkpoint: str) -> bool:
    """Whether the recording's actions came from these weights (its SHA-256 matches the file's)."""
    from xuav_jax.flight.policy import digest

    return Path(checkpoint).exists() and str(rec.get("checkpoint_sha256", "")) == digest(checkpoint)


def load(scene: str, recording: str | None = None, checkpoint: str | None = None, episodes: int = 100, seed: int = 0,
         overrides=(), episode: int | None = None) -> tuple[dict, Path, str]:
    """``(recording, its path, the policy file to explain it with)``; see the module docstring."""
    if checkpoint and not Path(checkpoint).exists():
        raise UsageError(f"checkpoint {checkpoint} does not exist")
    path = Path(recording) if recording else Path("runs") / "eval" / scene / "episodes.npz"
    what = "" if episode is None else f" to re-simulate episode {episode}"
    if not path.exists():
        if recording:
            raise UsageError(f"recording {path} does not exist")
        writable_folder(path.parent)  # before the evaluation is flown
        print(f"no recording at {path}: re-running the evaluation ({episodes} episodes, seed {seed}){what} ...", file=sys.stderr)
        _simulate(scene, episodes, seed, overrides, path, checkpoint)
    rec = _read(path)
    chosen = _checkpoint(checkpoint, rec)
    if not _flown_by(rec, chosen):
        if recording:
            raise UsageError(f"recording {path} was not flown by the weights in {chosen}; "
                             "re-run python -m xuav_jax.eval with them, or pass the --checkpoint that flew it")
        writable_folder(path.parent)
        print(f"the recording at {path} was flown by other weights than {chosen}: re-running the evaluation "
              f"({episodes} episodes, seed {seed}) ...", file=sys.stderr)
        _simulate(scene, episodes, seed, overrides, path, chosen)
        rec = _read(path)
    return rec, path, chosen
