"""``release ship``: a finished run's policy becomes the shipped one, with its card.

:func:`finished_run` checks the run (a readable ``result.json`` with what the card records; a
policy that loads for the default env, passes the load check every policy load makes and gives
finite actions; the policy of the env step the result chose); :func:`ship` copies the policy to
``xuav_jax/assets/policies/suburban_sac.*`` and writes its card: the config tree, the preset
and commands that trained it, the env steps, the training wall clock and device, the git
commit, and the selection score that chose it.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import jax
import numpy as np

from xuav_jax.errors import UsageError
from xuav_jax.files import atomic_write_bytes, remove_stale_temps, writable_file
from xuav_jax.flight.policy import default_policy, numpy_forward
from xuav_jax.sac.checkpoint import CheckpointError, load_policy_params
from xuav_jax.sim import features

HINT = "ship a finished run (python -m xuav_jax.train)"
RESULT_FIELDS = ("wall_clock_s", "env_steps", "device", "final_success_rate")
"""what a run's ``result.json`` must hold for the card"""


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def read_result(path: Path) -> dict:
    """The finished run's ``result.json`` at ``path``; ``UsageError`` naming what is missing or invalid."""
    try:
        result = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"{path} is not readable JSON ({type(e).__name__}): {HINT}") from None
    if not isinstance(result, dict):
        raise UsageError(f"{path} is not a training result: {HINT}")
    missing = [k for k in RESULT_FIELDS if k not in result]
    if missing:
        raise UsageError(f"{path} has no {', '.join(missing)}: not the result of a finished run; {HINT}")
    rate = result["final_success_rate"]
    bad = [k for k, ok in (("wall_clock_s", _number(result["wall_clock_s"]) and result["wall_clock_s"] >= 0),
                           ("env_steps", isinstance(result["env_steps"], int) and result["env_steps"] > 0),
                           ("device", isinstance(result["device"], str)),
                           ("final_success_rate", rate is None or (_number(rate) and 0 <= rate <= 1))) if not ok]
    if bad:
        raise UsageError(f"{path} has an invalid {', '.join(bad)}: {HINT}")
    return result


def finished_run(run: Path) -> tuple[dict, dict]:
    """``(result, policy card)`` of the finished training run in ``run``: its result
    (:func:`read_result`) and a policy that loads for the default env (its contract: the shipped
    policy flies ``EnvConfig()``), passes the load check every policy load makes (finite, bounded
    weights: :func:`xuav_jax.sac.checkpoint.check_policy_params`), gives finite actions and is
    the one the result chose; else a ``UsageError`` naming the file."""
    for name in ("policy.msgpack", "policy.json", "result.json"):
        if not (run / name).is_file():
            raise UsageError(f"{run / name} does not exist: {HINT}")
    result = read_result(run / "result.json")
    contract = features.Contract()  # EnvConfig()'s
    try:
        params, card = load_policy_params(run / "policy", action_size=features.NUM_ACTIONS, contract=contract)
    except CheckpointError as e:
        raise UsageError(f"{e}: {HINT}") from None
    try:  # the load checked every number (finite, bounded); the layers must also chain
        action = numpy_forward(jax.device_get(params), np.zeros((1, contract.layout.num_features), np.float32))
        works = action.shape == (1, features.NUM_ACTIONS) and bool(np.isfinite(action).all())
    except (KeyError, TypeError, ValueError):
        works = False
    if not works:
        raise UsageError(f"policy {run / 'policy.msgpack'} is corrupt (its layers do not fit together): {HINT}")
    chosen = result.get("policy_env_steps")
    if chosen is not None and card.get("env_steps") is not None and chosen != card["env_steps"]:
        raise UsageError(f"{run / 'policy.json'} is of env step {card['env_steps']} but {run / 'result.json'} chose the "
                         f"policy of env step {chosen}: the policy is not this run's; {HINT}")
    return result, card


def reproduces(result: dict, commit: str) -> str:
    """What gives these bytes again, and what does not, for the card."""
    machine = result.get("machine") or {}
    seed = result.get("seed", 0)
    return (f"bit for bit: python -m xuav_jax.train --seed {seed} (make train) at commit {commit} on a CPU of the same model "
            f"({machine.get('cpu_model')}, {machine.get('cpu_id') or 'id not recorded'}) with the flags it pins "
            f"({machine.get('xla_flags')}) and the same package versions, on any number of its cores; on another CPU model "
            "the same command trains another sample of the same recipe (results/make_train_seeds.md is the distribution)")


def ship(run: Path, trained_by: str, commit: str | None = None, target: Path | None = None, preset: str = "cpu") -> dict:
    """Copy ``run``'s policy to the shipped policy (``target``, default the package's) with its card,
    once :func:`finished_run` has checked it and the target is writable; the card."""
    result, card = finished_run(run)
    target = Path(target or default_policy())
    weights, card_path = target.with_suffix(".msgpack"), target.with_suffix(".json")
    writable_file(weights)
    writable_file(card_path)
    card.update({
        "trained_by": trained_by, "preset": preset, "training_commands": result.get("commands"),
        "git_commit": commit or git_commit(), "training_wall_clock_s": result["wall_clock_s"],
        "training_env_steps": result["env_steps"], "device": result["device"],
        "success_rates": {"suburban training layouts, final evaluation": result["final_success_rate"]},
        "reproduces": reproduces(result, commit or git_commit()),
    })
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(weights, card_path)
    atomic_write_bytes(weights, (run / "policy.msgpack").read_bytes())
    card["weights"] = weights.name
    atomic_write_bytes(card_path, (json.dumps(card, indent=2) + "\n").encode())
    return card


def git_commit() -> str:
    """The package's git commit now (``unknown`` outside a checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"
