"""The one rollout engine: every env runs exactly one episode (a host loop over jitted chunks).

Evaluations (Table I), the evaluations during training and every experiment fly episodes
through :func:`run_episodes`.  Episode ``k`` uses the ``k``-th key of
``split(key, num_episodes)``, so a seed gives the same goals and flights everywhere.  With
``devices`` > 1 the episodes are split over this process's devices (``shard_map``, no
communication); episode ``k`` keeps its key and its index, so the results match one device.
The jitted programs are cached per (env, policy, episode count), so repeated evaluations
during training compile once.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.parallel import AXIS, REPLICATED, SPLIT, DataParallel, device_mesh
from xuav_jax.sim.env import OUTCOMES, SUCCESS

TIME_MAJOR = jax.sharding.PartitionSpec(None, AXIS)  # (steps, episodes, ...) split on the episodes


@functools.lru_cache(maxsize=8)
def _programs(env, policy, with_params: bool, n_run: int, chunk: int, devices: int | None, record: bool):
    """The jitted reset and chunk-of-steps programs for one rollout shape."""
    dp = DataParallel(device_mesh(devices, local=True))
    act = policy if with_params else (lambda _params, obs: policy(obs))

    def one(params, carry, _):
        s, alive = carry
        a = act(params, s.obs)
        nxt = jax.vmap(env.step)(s, a)
        rec = (s.obs, a, s.pipeline_state.qpos) if record else ()
        ended = alive & (nxt.done > 0)
        # Freeze finished episodes: their state stays the one they ended in.
        nxt = jax.tree_util.tree_map(lambda x, y: jnp.where(alive.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), nxt, s)
        return (nxt, alive & ~ended), (rec, ended, nxt.info["outcome"], nxt.metrics["episode_return"],
                                       nxt.metrics["episode_length"])

    reset = dp.jit(jax.vmap(env.reset), SPLIT, SPLIT)
    run_chunk = dp.jit(lambda params, c: jax.lax.scan(functools.partial(one, params), c, None, length=chunk),
                       (REPLICATED, SPLIT), (SPLIT, TIME_MAJOR))
    return dp, reset, run_chunk


def run_episodes(env, policy: Callable, num_episodes: int, seed: int = 0, *, key: jax.Array | None = None,
                 keys: jax.Array | None = None, params=None, record: bool = False, chunk: int = 50, progress=None, devices: int | None = 1) -> dict:
    """Run ``num_episodes`` episodes in parallel (one per env) until each has ended once.

    ``policy(obs (N, F)) -> actions (N, 2)`` (F = ``env.observation_size``), or ``policy(params, obs)`` when ``params`` is
    given (so new parameters do not recompile).  Episode ``k`` uses the reset key
    ``split(key or PRNGKey(seed), num_episodes)[k]`` (or ``keys[k]``, one key per episode).  Returns per-episode ``outcome`` (index
    into :data:`xuav_jax.sim.env.OUTCOMES`), ``length``, ``return``, ``goal`` (N, 2) and, with
    ``record``, per-step ``obs`` (T, N, F), ``action`` (T, N, 2), ``xy`` (T + 1, N, 2) and
    ``yaw`` (T + 1, N); steps after an episode's end are padding (see ``length``).
    ``devices``: split the episodes over this many local devices (``None``: all); a count that
    does not divide ``num_episodes`` gets padding episodes that start finished and are dropped.
    """
    n = int(num_episodes)
    devices_n = len(jax.local_devices()) if devices is None else int(devices)
    n_run = -(-n // devices_n) * devices_n  # episodes padded to a multiple of the devices
    dp, reset, run_chunk = _programs(env, policy, params is not None, n_run, int(chunk), devices, bool(record))
    if keys is None:
        keys = jax.random.split(jax.random.PRNGKey(seed) if key is None else key, n)
    if n_run > n:
        keys = jnp.concatenate([keys, jnp.broadcast_to(keys[:1], (n_run - n, *keys.shape[1:]))])
    state = reset(keys)
    carry = (state, jax.device_put(np.arange(n_run) < n, state.obs.sharding))  # padding starts finished
    goal = np.asarray(state.info["goal"])[:n]
    outcome = np.zeros(n, np.int64)
    length = np.zeros(n, np.int64)
    ret = np.zeros(n, np.float64)
    obs_l, act_l, qpos_l = [], [], []
    max_steps = env.config.max_steps if hasattr(env, "config") else env.max_steps
    for _ in range(-(-max_steps // chunk)):
        carry, (rec, ended, oc, er, st) = run_chunk(params, carry)
        ended, oc, er, st = (np.asarray(x)[:, :n] for x in (ended, oc, er, st))
        for t in range(chunk):
            idx = np.nonzero(ended[t])[0]
            outcome[idx], ret[idx], length[idx] = oc[t, idx], er[t, idx], st[t, idx]
        if record:
            obs_l.append(np.asarray(rec[0])[:, :n])
            act_l.append(np.asarray(rec[1])[:, :n])
            qpos_l.append(np.asarray(rec[2])[:, :n])
        if progress is not None:
            progress(int((~np.asarray(carry[1])[:n]).sum()))
        if not bool(np.asarray(carry[1]).any()):
            break
    out = {"outcome": outcome, "length": length, "return": ret, "goal": goal}
    if record:
        qpos = np.concatenate(qpos_l + [np.asarray(carry[0].pipeline_state.qpos)[None, :n]], 0)
        out.update(obs=np.concatenate(obs_l), action=np.concatenate(act_l), xy=qpos[..., :2], yaw=qpos[..., 2])
    return out


def outcome_counts(outcome: np.ndarray) -> dict[str, int]:
    """Counts per outcome name (``running`` excluded: an episode still running at the end cannot happen,
    the time limit ends it)."""
    return {name: int((outcome == i).sum()) for i, name in enumerate(OUTCOMES) if name != "running"}


def success_rate(env, policy: Callable, num_episodes: int, key: jax.Array, params=None) -> dict:
    """Deterministic success over ``num_episodes`` fresh episodes: ``success_rate``, the share of
    each outcome, ``mean_return``, ``mean_length`` and ``num_episodes``."""
    out = run_episodes(env, policy, num_episodes, key=key, params=params)
    counts = outcome_counts(out["outcome"])
    summary = {"success_rate": float(np.mean(out["outcome"] == SUCCESS))}
    summary.update({name: count / num_episodes for name, count in counts.items() if name != "success"})
    summary.update(mean_return=float(out["return"].mean()), mean_length=float(out["length"].mean()),
                   num_episodes=int(num_episodes))
    return summary
