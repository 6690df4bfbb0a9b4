"""The best-policy selector: deterministic evaluations during training pick the policy that ships.

Every ``eval_every_steps`` env steps (and at the end) each seed's current deterministic policy
flies ``eval_during_episodes`` episodes of the selection env (validation layouts that no
result table reports, or the training env) with the same reset keys every time (its own
seed's), so the scores compare.  Each evaluated policy is kept as ``evaluated/policy_<step>.*``
(so every candidate can be flown again off-line), and the one that ships is the **latest whose
score is within** ``select_tolerance`` **of the best score** (0: the best; ties: the later),
exported as ``best_policy.*``: with a few hundred episodes a one-point difference is noise, and
early policies that win by noise are the ones that fail on unseen scenes.  The rule needs only
the best score so far: a new policy is taken when it is within the tolerance of the best
(itself included), which leaves, after any number of evaluations, the latest policy within the
tolerance of the final best.  All seeds fly in one rollout (:func:`success_rates`).
Triggered by env steps, never by wall clock, so a seed picks the same policy on every run of
one program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.networks import policy_apply
from xuav_jax.sim.rollout import outcome_counts, run_episodes

EVAL_KEY_SALT = 0xE7A1  # evaluation keys fold this into the run seed (the final evaluation uses another)


def _stacked_policy(num_seeds: int):
    """``policy(params with a leading seed axis, obs (S * E, obs_size))``: episode block ``s`` flies seed ``s``."""
    def policy(params, obs):
        per_seed = obs.reshape((num_seeds, -1) + obs.shape[1:])
        return jax.vmap(policy_apply)(params, per_seed).reshape(obs.shape[:1] + (-1,))

    return policy


_POLICIES: dict[int, object] = {}


def episode_keys(seeds, salt: int, episodes: int) -> jax.Array:
    """Reset keys, seed-major: seed ``s``'s ``episodes`` keys are ``split(fold_in(PRNGKey(s), salt), episodes)``."""
    return jnp.concatenate([jax.random.split(jax.random.fold_in(jax.random.PRNGKey(s), salt), episodes) for s in seeds])


def success_rates(env, params, episodes: int, keys: jax.Array) -> list[dict]:
    """Per seed: ``success_rate`` and outcome ``counts`` of its policy (``params``: a leading seed
    axis of S) over its ``episodes`` episodes (``keys``: S * episodes reset keys, seed-major)."""
    num_seeds = int(jax.tree.leaves(params)[0].shape[0])
    policy = _POLICIES.setdefault(num_seeds, _stacked_policy(num_seeds))
    out = run_episodes(env, policy, num_seeds * episodes, keys=keys, params=params)
    outcome = out["outcome"].reshape(num_seeds, episodes)
    rows = []
    for s in range(num_seeds):
        counts = outcome_counts(outcome[s])
        rows.append({"success_rate": counts["success"] / episodes, "counts": counts})
    return rows


def stacked_policy_params(trainer, ts):
    """Every seed's policy params (a leading seed axis), on the host."""
    return jax.device_get(jax.vmap(trainer.policy_params)(jax.device_get(ts)))


class BestPolicy:
    """Each seed's evaluations during training and best policy so far, kept in a :class:`RunFolder`."""

    def __init__(self, env, trainer, config, folder, selection_name: str):
        self.env, self.trainer, self.folder, self.name = env, trainer, folder, selection_name
        self.seeds = folder.seeds
        self.every = config.train.eval_every_steps
        self.episodes = config.train.eval_during_episodes
        self.tolerance = config.train.select_tolerance
        self.keys = episode_keys(self.seeds, EVAL_KEY_SALT, self.episodes)
        self.evals: list[list[dict]] = [[] for _ in self.seeds]
        self.best = None  # stacked params of each seed's best policy
        self.best_success = [-1.0] * len(self.seeds)
        self.best_steps = [0] * len(self.seeds)

    @property
    def enabled(self) -> bool:
        return self.every > 0

    def stacked_template(self, ts):
        """The structure of the stacked best params, for restoring them from a checkpoint."""
        return stacked_policy_params(self.trainer, ts)

    def state(self) -> dict:
        """What a checkpoint keeps (JSON-ready); the best params go beside it as a tree."""
        return {"evals": self.evals, "best_success": self.best_success, "best_steps": self.best_steps}

    def restore(self, state: dict, best) -> None:
        """On resume: the evaluations and best policies a checkpoint kept."""
        self.evals = [list(e) for e in state["evals"]]
        self.best_success, self.best_steps = list(state["best_success"]), list(state["best_steps"])
        self.best = best if any(b >= 0 for b in self.best_success) else None

    def due(self, prev_steps: int, env_steps: int, last: bool) -> bool:
        """Whether an evaluation falls in the call that took the run from ``prev_steps`` to ``env_steps``."""
        return self.enabled and (env_steps // self.every > prev_steps // self.every or last)

    def evaluate(self, ts, env_steps: int, wall_clock: float) -> list[dict]:
        """Score every seed's current policy, keep each one the rule takes (see the module); returns the points."""
        params = stacked_policy_params(self.trainer, ts)
        rates = success_rates(self.env, params, self.episodes, self.keys)
        points = [{"env_steps": env_steps, "wall_clock_s": round(wall_clock, 3), "success_rate": r["success_rate"]} for r in rates]
        top = [max([p["success_rate"]] + [e["success_rate"] for e in evals]) for p, evals in zip(points, self.evals)]
        improved = np.array([p["success_rate"] >= t - self.tolerance - 1e-12 for p, t in zip(points, top)])
        if self.best is None:
            self.best = params
        else:
            pick = lambda new, old: np.where(improved.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
            self.best = jax.tree.map(pick, params, self.best)
        for i, point in enumerate(points):
            self.evals[i].append(point)
            self._export(i, "evaluated/policy_%07d" % env_steps, jax.tree.map(lambda x: x[i], params), env_steps, point["success_rate"])
            if improved[i]:
                self.best_success[i], self.best_steps[i] = point["success_rate"], env_steps
                self._export(i, "best_policy", self.seed_best(i), env_steps, point["success_rate"])
            self.folder.write_json("evals.json", self.evals[i], seed_index=i)
        return points

    def _export(self, index: int, name: str, params, env_steps: int, success_rate: float) -> None:
        ckpt.export_policy(self.folder.seed_dir(index) / name, params, self.folder.config, *self.folder.sizes,
                           {"env": self.folder.env_name, "seed": self.seeds[index], "env_steps": env_steps,
                            "selection_success_rate": success_rate, "selection_env": self.name,
                            "selection_episodes": self.episodes}, within=self.folder.dir)

    def seed_best(self, index: int):
        """Seed ``index``'s best params so far (None before the first evaluation)."""
        return None if self.best is None else jax.tree.map(lambda x: x[index], self.best)
