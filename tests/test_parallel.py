"""Data parallelism: 2 devices train like 1 (same global batch and seed), clear device errors.

The test session keeps one CPU device; the 2-device runs happen in a child process started
with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` (set before jax is imported):
this file run as a script.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from xuav_jax import tree
from xuav_jax.config import PRESETS
from xuav_jax.parallel import DeviceError, device_mesh
from xuav_jax.sac.training import check_split

REPO = Path(__file__).resolve().parents[1]
TWO_DEVICES = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
# 10 iterations in 2 calls; updates once 32 transitions are stored (iteration 4 on): 14 updates
CONFIG = tree.replace(PRESETS["cpu"], {
    "train.num_envs": 8,
    "train.iterations_per_call": 5,
    "train.updates_per_iteration": 2,
    "train.replay_capacity": 400,
    "train.learning_starts": 16,
    "sac.batch_size": 32,
    "sac.actor_hidden": (16, 16),
    "sac.critic_hidden": (16, 16),
})


def _check(config, devices: int) -> None:
    check_split(config.train, config.sac, devices)


def _child_train(out: str) -> None:
    """Train CONFIG on the toy env on 1 and on 2 devices; write both states and facts to ``out``."""
    from xuav_jax.sac.toy import PointToTarget
    from xuav_jax.sac.training import make_trainer

    assert jax.device_count() == 2
    arrays, facts = {}, {}
    for n in (1, 2):
        traces = []

        class Counting(PointToTarget):
            def step(self, state, action):
                traces.append(1)
                return super().step(state, action)

        trainer = make_trainer(Counting(), CONFIG.train, CONFIG.sac, device_mesh(n))
        ts = trainer.init(jax.random.PRNGKey(0))
        ts, env_state, buffer = trainer.reset(ts)
        losses = []
        for _ in range(2):
            ts, env_state, buffer, summary = trainer.train_call(ts, env_state, buffer)
            losses.append([float(summary[k]) for k in ("critic_loss", "actor_loss", "alpha_loss", "q_mean")])
        leaves = jax.tree.leaves(ts)
        # the replicated state is bit-identical on every device
        same = all(all(np.array_equal(s.data, x.addressable_shards[0].data) for s in x.addressable_shards) for x in leaves)
        for i, x in enumerate(leaves):
            arrays[f"d{n}_{i}"] = np.asarray(x)
        facts[n] = {
            "losses": losses,
            "updates": int(ts.updates),
            "replay_size": int(buffer.size),
            "replicas_identical": same,
            "state_devices": len(leaves[0].sharding.device_set),
            "env_state_per_device": [s.data.shape[0] for s in env_state.obs.addressable_shards],
            "buffer_rows_per_device": [s.data.shape[0] for s in buffer.data.reward.addressable_shards],
            "compilations": trainer.train_call._cache_size(),
            "step_traces": len(traces),
        }
    facts["rollout"] = _child_rollout(arrays)
    np.savez(out, **arrays)
    Path(out).with_suffix(".json").write_text(json.dumps(facts))


def _child_rollout(arrays: dict) -> dict:
    """``run_episodes`` of 5 toy episodes on 1 and on 2 devices (one padding episode) into ``arrays``."""
    from typing import NamedTuple

    import jax.numpy as jnp

    from xuav_jax.sac.toy import PointToTarget
    from xuav_jax.sim.rollout import run_episodes

    class Pose(NamedTuple):
        qpos: jax.Array  # (3,): the 2-D point, a zero "yaw"

    class ToyNav(PointToTarget):
        """The toy env with a pose for ``run_episodes`` to record (qpos)."""

        def _with_pose(self, state):
            return state.replace(pipeline_state=Pose(jnp.concatenate([state.info["pos"], jnp.zeros((1,), jnp.float32)])))

        def reset(self, rng):
            return self._with_pose(super().reset(rng))

        def step(self, state, action):
            return self._with_pose(super().step(state, action))

    env = ToyNav(dims=2)
    policy = jax.jit(lambda obs: jnp.clip(-3.0 * obs[:, :2], -1.0, 1.0) + 0.1)  # (N, 4) -> (N, 2)
    runs = {d: run_episodes(env, policy, 5, seed=3, record=True, chunk=2, devices=d) for d in (1, 2)}
    for d, rec in runs.items():
        for k, v in rec.items():
            arrays[f"roll{d}_{k}"] = v
    return {"keys": sorted(runs[1])}


@pytest.fixture(scope="module")
def two_device_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("parallel") / "train.npz"
    subprocess.run([sys.executable, __file__, "train", str(out)], cwd=REPO, env=TWO_DEVICES, check=True,
                   capture_output=True, text=True, timeout=300)
    facts = json.loads(out.with_suffix(".json").read_text())
    return np.load(out), {int(k) if k.isdigit() else k: v for k, v in facts.items()}


def test_two_devices_train_like_one(two_device_run):
    arrays, facts = two_device_run
    one, two = facts[1], facts[2]
    assert one["updates"] == two["updates"] == 14 and one["replay_size"] == two["replay_size"] == 80
    np.testing.assert_allclose(two["losses"], one["losses"], rtol=1e-4, atol=1e-5)
    names = sorted(k[3:] for k in arrays.files if k.startswith("d1_"))
    assert names and len(names) == sum(k.startswith("d2_") for k in arrays.files)
    for name in names:  # parameters, targets, Adam moments, normaliser, counters, RNG
        a, b = arrays[f"d1_{name}"], arrays[f"d2_{name}"]
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-5, err_msg=f"leaf {name}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"leaf {name}")


def test_two_devices_split_envs_and_replay_and_compile_once(two_device_run):
    _, facts = two_device_run
    two = facts[2]
    assert two["state_devices"] == 2 and two["replicas_identical"]
    assert two["env_state_per_device"] == [4, 4] and two["buffer_rows_per_device"] == [200, 200]
    for n in (1, 2):  # two calls, one compilation, env.step traced once
        assert facts[n]["compilations"] == 1, facts[n]
        assert facts[n]["step_traces"] == 1, facts[n]


def test_rollouts_on_two_devices_match_one_device(two_device_run):
    """Episode k keeps its reset key and index; 5 episodes on 2 devices run one padding episode."""
    arrays, facts = two_device_run
    keys = facts["rollout"]["keys"]
    assert {"outcome", "length", "return", "obs", "action", "xy", "yaw", "goal"} <= set(keys)
    for k in keys:
        one, two = arrays[f"roll1_{k}"], arrays[f"roll2_{k}"]
        assert (one.shape[0] if k in ("outcome", "length", "return", "goal") else one.shape[1]) == 5, (k, one.shape)
        np.testing.assert_array_equal(two, one, err_msg=k)
    assert set(arrays["roll1_outcome"]) <= {1, 3, 4} and arrays["roll1_length"].min() >= 1


def test_split_errors_name_the_field():
    _check(CONFIG, 2)
    _check(tree.replace(CONFIG, "train.replay_capacity", 404), 1)  # one device: any capacity
    with pytest.raises(DeviceError, match="num_envs 6 does not split evenly over 4 devices"):
        _check(tree.replace(CONFIG, "train.num_envs", 6), 4)
    with pytest.raises(DeviceError, match="batch_size 32 does not split evenly over 3 devices"):
        _check(tree.replace(CONFIG, {"train.num_envs": 9, "train.replay_capacity": 405}), 3)
    with pytest.raises(DeviceError, match="replay_capacity 404 must be a multiple of num_envs 8"):
        _check(tree.replace(CONFIG, "train.replay_capacity", 404), 2)
    with pytest.raises(DeviceError, match=r"--devices 3 but only 1 cpu device"):
        device_mesh(3)


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "xuav_jax.train", "--env", "toy", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_cli_device_errors_exit_2_with_one_line(tmp_path):
    proc = _cli("--devices", "3", "--runs-dir", str(tmp_path))
    assert proc.returncode == 2 and proc.stdout == ""
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "--devices 3 but only 1 cpu device(s)" in err[0], proc.stderr
    proc = _cli("--devices", "2", "--num-envs", "7", "--runs-dir", str(tmp_path), env=TWO_DEVICES)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert "num_envs 7 does not split evenly over 2 devices" in err[0]
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("XUAV_TEST_MULTIPROCESS") != "1",
                    reason="two training processes take ~30 s on 2 cores; set XUAV_TEST_MULTIPROCESS=1")
def test_two_processes_train_like_one_device(two_device_run, tmp_path):
    """Two processes of one CPU device each (jax.distributed, gloo): one run, written by process 0 only."""
    import socket

    from xuav_jax.sac import load_checkpoint, make_trainer
    from xuav_jax.sac.toy import PointToTarget

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    flags = ["--env", "toy", "--name", "mp", "--total-env-steps", "80", "--eval-episodes", "0", "--eval-every-steps", "0",
             "--time-budget-s", "0", "--checkpoint-every-s", "0", "--coordinator-address", f"localhost:{port}",
             "--num-processes", "2"]
    for name in ("num_envs", "iterations_per_call", "updates_per_iteration", "replay_capacity", "learning_starts",
                 "batch_size", "actor_hidden", "critic_hidden"):
        value = getattr(CONFIG.sac, name) if hasattr(CONFIG.sac, name) else getattr(CONFIG.train, name)
        flags += ["--" + name.replace("_", "-"), *map(str, value if isinstance(value, tuple) else (value,))]
    procs = [subprocess.Popen([sys.executable, "-m", "xuav_jax.train", *flags, "--process-id", str(i),
                               "--runs-dir", str(tmp_path / f"p{i}")], cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in (0, 1)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    # (gloo, the CPU collectives, prints a line of its own on each process)
    assert outs[0][0].splitlines()[-1].startswith("done: 80 env steps") and "done" not in outs[1][0]
    assert not (tmp_path / "p1").exists()  # process 1 writes nothing
    result = json.loads((tmp_path / "p0" / "mp" / "result.json").read_text())
    assert result["devices"] == 2 and result["processes"] == 2
    # a run's checkpoint carries the seed axis (one seed: S = 1); the one-device run has none
    template = make_trainer(PointToTarget(), CONFIG.train, CONFIG.sac, seed_axis=True).init(jax.random.PRNGKey(0)[None])
    ts, _ = load_checkpoint(tmp_path / "p0" / "mp" / "checkpoint.msgpack", template)
    arrays, _ = two_device_run
    for i, x in enumerate(jax.tree.leaves(ts)):
        np.testing.assert_allclose(np.asarray(x)[0], arrays[f"d1_{i}"], rtol=1e-4, atol=1e-5, err_msg=f"leaf {i}")


if __name__ == "__main__":
    {"train": _child_train}[sys.argv[1]](*sys.argv[2:])
