"""The host loop of a training run (Brax's shape): call the jitted training step, hand each call's
metrics to a progress callback, evaluate and checkpoint between calls.

:meth:`xuav_jax.sac.run.Run.train`, the one way in (its checks, lock and discard), hands
``_run_training`` the run's :class:`~xuav_jax.sac.run_folder.RunFolder`; it trains (or
continues) a run of one or many seeds until ``total_env_steps`` (the budget that makes a run
reproducible) or the ``time_budget_s`` safety cap; the policies the
:class:`~xuav_jax.sac.selection.BestPolicy` keeps ship.  SIGINT and SIGTERM
(:mod:`xuav_jax.signals`) before the first call has ended stop it at once (``Run`` removes the
run folder it made); after that they stop it after the current call with a checkpoint
(:class:`Interrupted`); a resume restores the replay buffer, env states and keys, so it gives
the policy the uninterrupted run gives.  SIGHUP and SIGQUIT are stops like SIGTERM.
With several processes every process runs this; only process 0 writes, evaluates and
reports, and its clock decides when to stop.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax import signals
from xuav_jax.files import portable
from xuav_jax.machine import fingerprint
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.run_folder import RunFolder, plot_curve
from xuav_jax.sac.selection import BestPolicy, episode_keys, stacked_policy_params, success_rates
from xuav_jax.sac.training import make_trainer
from xuav_jax.tree import to_dict

FINAL_KEY_SALT = 0x5EED  # the final evaluation's episodes: the same on every call, apart from the selection's


def make_environments(env_name: str, config):
    """The training env and the selection env (validation layouts, or None) of a run."""
    if env_name == "toy":
        from xuav_jax.sac.toy import PointToTarget

        return PointToTarget(), None, "toy"
    from xuav_jax.sim.env import make_env

    env = make_env(config.env)
    seeds = config.train.select_scene_seeds
    if not (seeds and config.train.eval_every_steps > 0):
        return env, None, env.scene_name
    select = make_env(config.env, seeds=seeds)
    return env, select.fixed_start(), f"{select.scene_name} (scene seeds {', '.join(map(str, seeds))})"


class NonFiniteError(Exception):
    """A loss or parameter went NaN/inf: the run stops, the last good checkpoint stays."""


class Interrupted(Exception):
    """A stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT): the run stopped after saving a checkpoint (``signum``: which)."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


def _stop_everywhere(stop: bool) -> bool:
    """Process 0's decision, for every process (each must make the same number of calls)."""
    if jax.process_count() == 1:
        return stop
    from jax.experimental import multihost_utils

    return bool(multihost_utils.broadcast_one_to_all(np.int32(stop)))


def _run_training(env, config, folder: RunFolder, stop: signals.Stopper, *, kept, mesh=None, select_env=None,
                  selection_name: str | None = None, resume: bool = False, progress_fn=None, command: str = "") -> dict:
    """Train (or continue, ``resume``) the run of ``folder`` on ``env`` with ``config`` (the tree),
    ``stop`` the signal handling; return its result.  Called by :meth:`xuav_jax.sac.run.Run.train`
    alone, which has checked the recipe and the checkpoint, holds the lock, and removes the
    folder it made if this fails or is stopped before ``kept()`` (called once each training call
    has ended: the run holds progress).

    Every state leaf carries a leading seed axis (``folder.seeds``, trained together in one
    program; one seed is S = 1 of the same loop).  ``select_env``: the env the evaluations during
    training fly (default ``env`` with the paper's start).  ``progress_fn(rows, points)``: called
    after every call with its CSV rows (one per seed) and the evaluation points, if one ran.
    Raises :class:`NonFiniteError`, and :class:`Interrupted` on a signal.
    """
    lead, t, seeds = folder.lead, config.train, folder.seeds
    trainer = make_trainer(env, t, config.sac, mesh, num_seeds=len(seeds), seed_axis=True)
    eval_env = env.fixed_start() if hasattr(env, "fixed_start") else env  # evaluations start where the paper's do
    selector = BestPolicy(select_env or eval_env, trainer, config, folder, selection_name or getattr(env, "scene_name", folder.env_name))
    carry = trainer.reset(trainer.init(jnp.stack([jax.random.PRNGKey(s) for s in seeds])))
    cost = trainer.training_flops(*carry) if trainer.mesh.size == 1 else None  # XLA's count of one call's two bodies
    (ts, env_state, buffer), wall0 = folder.start(carry, selector, resume, command)
    env_steps, wall, t_start, t_ckpt = _steps(ts), wall0, time.perf_counter(), time.perf_counter()
    try:
        while not _stop_everywhere(env_steps >= t.total_env_steps or 0 < t.time_budget_s <= wall):
            t_call = time.perf_counter()
            ts, env_state, buffer, s = trainer.train_call(ts, env_state, buffer)
            kept()  # progress from here on: a failure or a stop keeps the folder
            stop.keep("finishing the current training call, then saving a checkpoint")
            s = jax.device_get(s)
            if not np.all(s["finite"]):  # the summary is replicated: every process stops here
                bad = [seed for seed, ok in zip(seeds, np.asarray(s["finite"]).reshape(-1)) if not ok]
                last = ckpt.read_checkpoint_meta(folder.checkpoint) if lead else {"env_steps": "?"}
                raise NonFiniteError(f"non-finite loss or parameter (seed {', '.join(map(str, bad))}) in the call ending at env step "
                                     f"{_steps(ts)}; stopped, last good checkpoint {folder.checkpoint} (env step {last['env_steps']}) is kept")
            prev, env_steps = env_steps, _steps(ts)
            wall = wall0 + time.perf_counter() - t_start
            rows = folder.log(ts, s, wall, time.perf_counter() - t_call, t.num_envs * t.iterations_per_call)
            last = env_steps >= t.total_env_steps or 0 < t.time_budget_s <= wall
            points = selector.evaluate(ts, env_steps, wall) if lead and selector.due(prev, env_steps, last) else None
            if progress_fn is not None and lead:
                progress_fn(rows, points)
            signum = stop.signal  # read once: the checkpoint below is the one the stop line names
            if signum is not None or time.perf_counter() - t_ckpt >= t.checkpoint_every_s:
                folder.save((ts, env_state, buffer), selector, wall0 + time.perf_counter() - t_start)
                t_ckpt = time.perf_counter()
            if _stop_everywhere(signum is not None):
                raise _interrupted(signum, env_steps, folder)
        folder.save((ts, env_state, buffer), selector, wall)
    finally:
        folder.close()
    signum = stop.abort_mode()  # the run is saved whole: a signal from here on stops at once
    if _stop_everywhere(signum is not None):  # one that came during the last call or save stops here
        raise _interrupted(signum, env_steps, folder)
    if not lead:
        return {"env": folder.env_name, "run_dir": portable(folder.dir), "final_success_rate": None, "env_steps": env_steps,
                "process_index": jax.process_index()}
    return _finish(folder, trainer, ts, eval_env, selector, config, wall, cost)


def _interrupted(signum: int | None, env_steps: int, folder: RunFolder) -> Interrupted:
    return Interrupted(f"stopped by {signals.name(signum)} at env step {env_steps}; checkpoint saved "
                       f"({folder.checkpoint_bytes / 2**20:.0f} MiB with the replay buffer)", signum or 0)


def _steps(ts) -> int:
    """Env steps taken per seed (every seed takes the same)."""
    return int(np.asarray(jax.device_get(ts.env_steps)).reshape(-1)[0])


def training_flops(cost: dict | None, iterations: int, updates: int) -> dict:
    """A seed's training FLOPs by XLA's cost analysis (``Trainer.training_flops``): every
    iteration's env step and store plus every gradient update made; ``{}`` without a count."""
    if cost is None:
        return {}
    return {"training_flops": iterations * cost["collect_flops"] + updates * cost["update_flops"],
            "flops_per_update": cost["update_flops"], "flops_per_env_iteration": cost["collect_flops"]}


def _finish(folder: RunFolder, trainer, ts, eval_env, selector: BestPolicy, config, wall: float, cost: dict | None) -> dict:
    """Ship each seed's chosen policy (its best evaluated, else its last), score it on fresh episodes, write the records."""
    t, seeds = config.train, folder.seeds
    last = stacked_policy_params(trainer, ts)
    params = selector.best if selector.best is not None else last
    finals = [None] * len(seeds)
    if t.eval_episodes > 0:
        keys = episode_keys(seeds, FINAL_KEY_SALT, t.eval_episodes)
        finals = [{"success_rate": r["success_rate"], **{k: n / t.eval_episodes for k, n in r["counts"].items() if k != "success"},
                   "num_episodes": t.eval_episodes} for r in success_rates(eval_env, params, t.eval_episodes, keys)]
    device = trainer.mesh.devices.flat[0]
    cut = _steps(ts) < t.total_env_steps  # only the user's --time-budget-s ends a run early
    cut_note = {"cut_by_time_budget": (f"train.time_budget_s = {t.time_budget_s:g} s stopped it at env step {_steps(ts):,} "
                                       f"of {t.total_env_steps:,}: not the recipe's run") if cut else None}
    run = {**cut_note, "wall_clock_s": round(wall, 3), "env_steps": _steps(ts), "device": f"{device.platform}: {device.device_kind}",
           "machine": fingerprint(), "devices": trainer.mesh.size, "processes": jax.process_count(), "commands": folder.commands,
           "config": to_dict(config), "seeds": seeds, "checkpoint_bytes": folder.checkpoint_bytes}
    per_seed = []
    for i, seed in enumerate(seeds):
        chosen = selector.best_steps[i] if selector.best is not None else _steps(ts)
        final = finals[i]
        card = {"env": folder.env_name, "seed": seed, "env_steps": chosen, "final_success_rate": final and final["success_rate"],
                "machine": run["machine"], **cut_note}
        if selector.best is not None:
            card.update(selection_env=selector.name, selection_success_rate=selector.best_success[i],
                        selection_episodes=selector.episodes)
        seed_dir = folder.seed_dir(i)
        ckpt.export_policy(seed_dir / "policy", jax.tree.map(lambda x: x[i], params), config, *folder.sizes, card,
                           within=folder.dir)
        curve = folder.curve(seed)
        plot_curve(curve, seed_dir / "success_vs_time.png", f"{folder.env_name}: {folder.dir.name}" + ("" if len(seeds) == 1 else f", seed {seed}"),
                   selector.evals[i], within=folder.dir)
        tsi = jax.tree.map(lambda x: np.asarray(x)[i], jax.device_get((ts.iteration, ts.updates)))
        result = {"env": folder.env_name, "seed": seed, "run_dir": portable(seed_dir), "final_success_rate": final and final["success_rate"],
                  "final_eval": final, **run, "iterations": int(tsi[0]), "updates": int(tsi[1]),
                  **training_flops(cost, int(tsi[0]), int(tsi[1])), "curve": curve,
                  "eval_curve": {k: [p[k] for p in selector.evals[i]] for k in ("env_steps", "wall_clock_s", "success_rate")},
                  "policy_env_steps": chosen, "selection_env": selector.name if selector.enabled else None}
        if len(seeds) > 1:
            folder.write_json("result.json", result, seed_index=i)
        per_seed.append(result)
    if len(seeds) == 1:
        folder.write_json("result.json", per_seed[0])
        return per_seed[0]
    summary = {"env": folder.env_name, "run_dir": portable(folder.dir), **run, "per_seed": per_seed,
               "final_success_rate": None}
    folder.write_json("result.json", summary)
    return summary
