"""The recipe's levers and records: XLA's training FLOPs, the planned update count, the cosine
learning-rate decay, the averaged policy, and the table of separately trained runs."""

import json
from pathlib import Path

import jax
import numpy as np
import optax
import pytest

from xuav_jax import tree
from xuav_jax.config import PRESETS
from xuav_jax.release.runs import RunsError, read_runs
from xuav_jax.sac import make_trainer
from xuav_jax.sac.loop import training_flops
from xuav_jax.sac.toy import PointToTarget
from xuav_jax.sac.training import _adam, planned_updates

TINY = tree.replace(PRESETS["cpu"], {
    "train.num_envs": 8,
    "train.iterations_per_call": 10,
    "train.updates_per_iteration": 2,
    "train.replay_capacity": 4_000,
    "train.learning_starts": 200,
    "train.total_env_steps": 1_600,
    "sac.batch_size": 64,
    "sac.actor_hidden": (16, 16),
    "sac.critic_hidden": (16, 16),
})


def _run(config, calls: int):
    trainer = make_trainer(PointToTarget(), config.train, config.sac)
    carry = trainer.reset(trainer.init(jax.random.PRNGKey(0)))
    for _ in range(calls):
        *carry, summary = trainer.train_call(*carry)
    return trainer, carry


def test_training_flops_count_both_bodies_and_scale_with_width():
    counts = {}
    for width in (16, 32):
        config = tree.replace(TINY, {"sac.actor_hidden": (width, width), "sac.critic_hidden": (width, width)})
        trainer = make_trainer(PointToTarget(), config.train, config.sac)
        counts[width] = trainer.training_flops(*trainer.reset(trainer.init(jax.random.PRNGKey(0))))
    for c in counts.values():
        assert c["update_flops"] > 0 and c["collect_flops"] > 0
        assert c["per_call_flops"] == pytest.approx(TINY.train.iterations_per_call
                                                    * (c["collect_flops"] + 2 * c["update_flops"]))
    # the hidden 16x16 -> 32x32 products dominate an update: between 2x and 4x the FLOPs
    assert 2.0 < counts[32]["update_flops"] / counts[16]["update_flops"] < 4.0
    run = training_flops(counts[16], iterations=100, updates=150)
    assert run["training_flops"] == 100 * counts[16]["collect_flops"] + 150 * counts[16]["update_flops"]
    assert training_flops(None, 1, 1) == {}


def test_planned_updates_is_what_the_budget_makes():
    trainer, (ts, _, _) = _run(TINY, calls=TINY.train.total_env_steps // (8 * 10))
    assert int(ts.updates) == planned_updates(TINY.train, TINY.sac) > 0


def test_lr_decay_follows_a_cosine_to_its_floor():
    opt = _adam(1e-3, 0.0, decay_to=0.1, updates=100)
    params = {"w": np.ones(3, np.float32)}
    state = opt.init(params)
    steps = []
    for _ in range(101):
        update, state = opt.update({"w": np.ones(3, np.float32)}, state, params)
        steps.append(float(-update["w"][0]))
    # Adam's normalised step is ~lr for a constant gradient: 1e-3 first, 1e-4 at the end
    assert steps[0] == pytest.approx(1e-3, rel=1e-2) and steps[-1] == pytest.approx(1e-4, rel=1e-2)
    assert isinstance(_adam(1e-3, 0.0), type(optax.adam(1e-3)))  # decay_to = 1: plain Adam, as before


def test_policy_average_is_what_ships():
    avg = tree.replace(TINY, "sac.policy_average", 0.05)
    trainer, (ts, _, _) = _run(avg, calls=5)
    shipped = trainer.policy_params(ts)["actor"]
    leaves = lambda t: np.concatenate([np.ravel(x) for x in jax.tree.leaves(t)])  # noqa: E731
    assert np.allclose(leaves(shipped), leaves(ts.average_actor_params))
    assert not np.allclose(leaves(shipped), leaves(ts.actor_params))  # an average, not the actor
    plain, (ts0, _, _) = _run(TINY, calls=1)
    assert ts0.average_actor_params is None
    assert np.allclose(leaves(plain.policy_params(ts0)["actor"]), leaves(ts0.actor_params))


def _fake_run(folder, seed: int, config: dict):
    folder.mkdir(parents=True)
    (folder / "policy.msgpack").write_bytes(b"x")
    (folder / "result.json").write_text(json.dumps({"seed": seed, "config": config}))
    return folder


def test_read_runs_refuses_mixed_recipes_and_repeated_seeds(tmp_path):
    config = tree.to_dict(TINY)
    a = _fake_run(tmp_path / "a", 0, config)
    b = _fake_run(tmp_path / "b", 1, {**config, "train": {**config["train"], "seed": 1, "time_budget_s": 9.0}})
    assert [r["seed"] for r in read_runs([a, b])] == [0, 1]  # the seed and the wall-clock cap may differ
    c = _fake_run(tmp_path / "c", 2, {**config, "sac": {**config["sac"], "batch_size": 32}})
    with pytest.raises(RunsError, match="another recipe"):
        read_runs([a, c])
    with pytest.raises(RunsError, match="same seed"):
        read_runs([a, _fake_run(tmp_path / "d", 0, config)])
    with pytest.raises(RunsError, match="no finished run"):
        read_runs([tmp_path / "missing"])


REPO = Path(__file__).resolve().parents[1]


def test_the_pages_hold_what_the_result_files_give():
    """Every figure block of the README and docs/ is what ``release pages`` makes from its result file."""
    from xuav_jax.release import pages

    for page in {page for page, _ in pages.BLOCKS}:
        text = (REPO / page).read_text()
        assert pages.render(page, text, REPO) == text, f"{page}: run python -m xuav_jax.release pages"
