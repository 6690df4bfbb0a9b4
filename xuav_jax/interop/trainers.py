"""What other people's trainers need to bootstrap a time-limit step from the episode's own last observation.

A time-limit step (``truncated``, not ``terminated``) does not end the task: its transition's
target is ``r + gamma * Q(s_T, pi(s_T))`` at that episode's final observation ``s_T``.  A
trainer that bootstraps from any other observation (the next episode's first) learns values
of states the UAV never flew into; one that does not bootstrap there learns that hovering
until the time limit is worth as much as flying on.

* Stable-Baselines3 takes the single env (``gymnasium.make(ENV_ID)``; it refuses Gymnasium's
  vector envs).  Its ``DummyVecEnv`` keeps the truncating step's observation, which is ``s_T``,
  as ``info["terminal_observation"]`` and sets ``info["TimeLimit.truncated"]``; its replay
  buffer bootstraps such rows from it (``handle_timeout_termination``, its default).  Nothing
  to add.
* skrl on the vector env (``autoreset_mode="SameStep"``): its trainer hands the agent the
  step's observations as the next ones, and under SAME_STEP those of an ended sub-env are the
  next episode's first; its SAC bootstraps wherever ``terminated`` is false, so every
  time-limit row would bootstrap from another episode.  :func:`skrl_time_limits` makes the
  agent record ``info["final_obs"]`` there (:func:`bootstrap_observations`).
* skrl on the single env: its trainer resets the env itself after the ending step, whose
  observation is ``s_T``.  Nothing to add.

Nothing here imports SB3 or skrl.
"""

from __future__ import annotations

import functools

import numpy as np

from xuav_jax.errors import UserError


class TrainerAdapterError(UserError, ValueError):
    """An adapter used with an env it does not fit (one line)."""


def bootstrap_observations(next_obs, info: dict) -> np.ndarray:
    """The observation each row of a vector step must bootstrap from (N, F): ``next_obs`` (N, F),
    but ``info["final_obs"][k]`` where sub-env ``k``'s episode ended on this step (mask
    ``info["_final_obs"]``, Gymnasium's SAME_STEP convention)."""
    next_obs = np.asarray(next_obs)
    mask = info.get("_final_obs") if isinstance(info, dict) else None
    if mask is None or not np.any(mask):
        return next_obs
    out = np.array(next_obs, copy=True)
    for k in np.flatnonzero(mask):
        out[k] = info["final_obs"][k]
    return out


def _like(fixed: np.ndarray, rows):
    """``fixed`` as the array type of ``rows`` (numpy, or a jax array on its device)."""
    if isinstance(rows, np.ndarray):
        return fixed.astype(rows.dtype, copy=False)
    import jax

    if isinstance(rows, jax.Array):
        return jax.device_put(fixed.astype(rows.dtype, copy=False), next(iter(rows.devices())))
    raise TrainerAdapterError(f"skrl_time_limits takes numpy or jax observations (skrl's JAX backend), got "
                              f"{type(rows).__name__}")


def _record(record, **transition):
    """skrl's ``record_transition`` with the next observations of ended sub-envs replaced by their
    own final ones (``next_observations`` in skrl 2, ``next_states`` in skrl 1)."""
    key = "next_observations" if "next_observations" in transition else "next_states"
    ended = np.asarray(transition["terminated"]).reshape(-1).astype(bool) | \
        np.asarray(transition["truncated"]).reshape(-1).astype(bool)
    infos = transition.get("infos")
    if ended.any():
        if not isinstance(infos, dict) or "final_obs" not in infos:
            raise TrainerAdapterError("skrl_time_limits: a sub-env ended without info['final_obs']: use it with "
                                      "gymnasium.make_vec(..., autoreset_mode='SameStep') (a single env needs no adapter)")
        rows = transition[key]
        transition[key] = _like(bootstrap_observations(np.asarray(rows), infos), rows)
    return record(**transition)


def skrl_time_limits(agent):
    """``agent`` (an skrl agent trained on the SAME_STEP vector env) recording, for each sub-env
    whose episode ended on a step, that episode's own final observation as the next one: a
    time-limit row then bootstraps from it.  Returns ``agent`` (its ``record_transition`` wrapped;
    skrl's trainers call it by keyword)."""
    if not callable(getattr(agent, "record_transition", None)):
        raise TrainerAdapterError(f"skrl_time_limits takes an skrl agent (with record_transition), got {type(agent).__name__}")
    agent.record_transition = functools.partial(_record, agent.record_transition)
    return agent
