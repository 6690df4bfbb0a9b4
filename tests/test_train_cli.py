"""``python -m xuav_jax.train``: the NaN guard, bad inputs, --help, a killed run resumed."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from xuav_jax import train
from xuav_jax.sac import CheckpointError, load_checkpoint, load_policy, make_trainer, read_checkpoint_meta, save_checkpoint
from xuav_jax.sac.config import PRESETS, replace_flat
from xuav_jax.sac.toy import PointToTarget

REPO = Path(__file__).resolve().parents[1]
SMALL = {  # 80 env steps per call, updates from the 8th iteration on
    "num_envs": 8,
    "iterations_per_call": 10,
    "updates_per_iteration": 1,
    "replay_capacity": 2000,
    "learning_starts": 64,
    "batch_size": 32,
    "actor_hidden": (16, 16),
    "critic_hidden": (16, 16),
    "checkpoint_every_s": 0.0,
    "eval_episodes": 0,
    "eval_every_s": 0.0,
    "time_budget_s": 0.0,
}
CONFIG = replace_flat(PRESETS["cpu"], **SMALL)


def _flags(overrides: dict) -> list[str]:
    out = []
    for name, value in overrides.items():
        out.append("--" + name.replace("_", "-"))
        out.extend(str(v) for v in value) if isinstance(value, tuple) else out.append(str(value))
    return out


def _raw_state(checkpoint: Path) -> dict:
    """The checkpoint's TrainingState as nested dicts of numpy arrays (no template needed)."""
    return serialization.msgpack_restore(checkpoint.read_bytes())["state"]


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "xuav_jax.train", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


# --- in process ------------------------------------------------------------------------------


class NanAfter(PointToTarget):
    """The toy env whose rewards turn NaN from global step ``nan_from`` on."""

    def __init__(self, nan_from: int):
        super().__init__()
        self.nan_from = nan_from

    def reset(self, rng):
        state = super().reset(rng)
        return state.replace(info={**state.info, "clock": jnp.zeros((), jnp.int32)})

    def step(self, state, action):
        clock = state.info["clock"] + 1
        out = super().step(state, action)
        reward = jnp.where(clock >= self.nan_from, jnp.nan, out.reward)
        return out.replace(reward=reward, info={**out.info, "clock": clock})


def test_nan_guard_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(train, "make_environment", lambda name, *args: NanAfter(nan_from=25))  # NaN in call 3
    argv = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "nan", "--total-env-steps", "800", *_flags(SMALL)]
    assert train.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "non-finite" in err[0] and "env step 160" in err[0], err
    ckpt = tmp_path / "nan" / train.CHECKPOINT
    ts, meta = load_checkpoint(ckpt, make_trainer(PointToTarget(), CONFIG).init(jax.random.PRNGKey(0)))
    assert meta["env_steps"] == 160
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(ts) if np.issubdtype(np.asarray(x).dtype, np.floating))


# --- subprocess ------------------------------------------------------------------------------


def test_bad_inputs_exit_2_with_one_line(tmp_path):
    runs = str(tmp_path)
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / train.CHECKPOINT).write_bytes(b"\x92\xa3not a checkpoint")
    # a checkpoint of a 2-D toy (obs 4, action 2) resumed on the 1-D toy (obs 2, action 1)
    mismatch = tmp_path / "mismatch"
    mismatch.mkdir()
    env2 = PointToTarget(dims=2)
    ts = make_trainer(env2, CONFIG).init(jax.random.PRNGKey(0))
    save_checkpoint(mismatch / train.CHECKPOINT, ts, CONFIG, 4, 2, {"env": "toy"})
    with pytest.raises(CheckpointError, match="obs size 4 but the environment has 2"):
        load_checkpoint(mismatch / train.CHECKPOINT, ts, obs_size=2)

    cases = {
        "preset": (["--env", "toy", "--preset", "tpu"], "unknown preset"),
        "env": (["--env", "mars"], "invalid choice"),
        "run folder": (["--env", "toy", "--runs-dir", str(not_a_dir / "sub")], "cannot write the run folder"),
        "missing checkpoint": (["--env", "toy", "--runs-dir", runs, "--name", "nothing", "--resume"], "no checkpoint"),
        "corrupt checkpoint": (["--env", "toy", "--runs-dir", runs, "--name", "corrupt", "--resume"], "corrupt"),
        "mismatch": (["--env", "toy", "--runs-dir", runs, "--name", "mismatch", "--resume"], "obs size 4 but the environment has 2"),
    }
    procs = {name: _cli(*argv) for name, (argv, _) in cases.items()}  # in parallel: startup dominates
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert proc.returncode == 2, (name, proc.returncode, err)
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, err)
        assert cases[name][1] in lines[0], (name, lines[0])
        assert "Traceback" not in err + out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--num-envs", "0"], "num_envs must be >= 1"),
        (["--layouts", "0"], "layouts must be >= 1"),
        (["--num-envs", "many"], "invalid int value"),
        (["--learning-rate", "1"], "unrecognized arguments"),
        (["--resume"], "--resume needs --name"),
        (["--resume", "--name", "x", "--preset", "cpu"], "--preset cannot be combined with --resume"),
        (["--result-json", "/nonexistent/dir/r.json"], "its folder does not exist"),
        (["--select-scene-seeds", "4"], "needs a scene env"),
    ],
)
def test_bad_arguments_in_process(argv, message, tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / train.CHECKPOINT).write_bytes(b"")
    assert train.main(["--env", "toy", "--runs-dir", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err


def test_existing_run_needs_resume(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / train.CHECKPOINT).write_bytes(b"")
    assert train.main(["--env", "toy", "--runs-dir", str(tmp_path), "--name", "taken"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_help_lists_every_config_field():
    out = subprocess.run(
        [sys.executable, "-m", "xuav_jax.train", "--help"], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0
    from xuav_jax.sac.config import flat_fields

    for name, _, doc in flat_fields():
        assert "--" + name.replace("_", "-") in out.stdout
    assert "cpu 16, gpu 1024" in out.stdout  # preset values shown


def test_killed_run_resumes_from_last_checkpoint(tmp_path):
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "k", *_flags(SMALL)]
    proc = _cli(*flags, "--total-env-steps", "100000000")
    ckpt = tmp_path / "k" / train.CHECKPOINT
    deadline = time.time() + 120
    try:
        while time.time() < deadline and proc.poll() is None:
            if ckpt.exists() and read_checkpoint_meta(ckpt)["env_steps"] >= 160:
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        os.kill(proc.pid, signal.SIGKILL)  # no chance to clean up
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = read_checkpoint_meta(ckpt)  # the last checkpoint survived the kill intact
    saved = _raw_state(ckpt)
    steps = killed_at["env_steps"]
    assert steps >= 160 and steps % 80 == 0 and int(saved["env_steps"]) == steps

    resumed = _cli(*flags, "--resume", "--total-env-steps", str(steps + 160), "--eval-episodes", "20",
                   "--result-json", str(tmp_path / "r.json"))  # fmt: skip
    out, err = resumed.communicate(timeout=180)
    assert resumed.returncode == 0, err
    assert out.strip().startswith("done:")
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["env_steps"] == steps + 160 and result["iterations"] == killed_at["iteration"] + 20
    final = _raw_state(ckpt)
    assert int(final["env_steps"]) == steps + 160 and int(final["iteration"]) == int(saved["iteration"]) + 20
    # the replay is rebuilt: updates wait until it again holds learning_starts (64) transitions,
    # i.e. the 8th of the 20 new iterations; optimisers and normaliser continue, not restart
    new_updates = 20 - 8 + 1
    assert int(final["updates"]) == int(saved["updates"]) + new_updates
    for opt in ("actor_opt_state", "critic_opt_state", "alpha_opt_state"):
        assert int(final[opt]["0"]["count"]) == int(saved[opt]["0"]["count"]) + new_updates
    assert float(final["obs_stats"]["count"]) == float(saved["obs_stats"]["count"]) + 160
    assert not np.array_equal(final["log_alpha"], saved["log_alpha"])
    assert result["wall_clock_s"] >= killed_at["wall_clock_s"]
    assert {"curve", "final_success_rate", "wall_clock_s", "env_steps", "device", "command"} <= set(result)
    assert "--resume" in result["command"] and result["device"].startswith("cpu")
    rows = train._read_csv(tmp_path / "k" / "progress.csv")
    env_steps = [int(r["env_steps"]) for r in rows]
    assert env_steps == sorted(set(env_steps)) and env_steps[-1] == steps + 160
    run = tmp_path / "k"
    assert (run / "success_vs_time.png").stat().st_size > 0 and list(run.glob("events.out.tfevents.*"))
    policy_fn, card = load_policy(run / "policy", obs_size=2, action_size=1)
    assert card["env_steps"] == steps + 160 and card["final_success_rate"] == result["final_success_rate"]
    assert policy_fn(jnp.zeros((3, 2))).shape == (3, 1)


def test_evaluations_during_training_pick_and_ship_the_best_policy(tmp_path):
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "e", *_flags(SMALL)]
    proc = _cli(*flags, "--total-env-steps", "480", "--eval-every-s", "0.001", "--eval-during-episodes", "8",
                "--eval-episodes", "8", "--result-json", str(tmp_path / "r.json"))
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    evals = result["eval_curve"]
    assert len(evals["success_rate"]) >= 2 and evals["env_steps"] == sorted(evals["env_steps"])
    best = max(evals["success_rate"])
    best_steps = [s for s, r in zip(evals["env_steps"], evals["success_rate"]) if r == best][-1]
    assert result["policy_env_steps"] == best_steps  # the shipped policy is the best evaluated one
    card = json.loads((tmp_path / "e" / "policy.json").read_text())
    assert card["env_steps"] == best_steps
    assert json.loads((tmp_path / "e" / "best_policy.json").read_text())["selection_success_rate"] == best


def test_evaluations_during_training_fly_the_selection_env(tmp_path):
    # Training on the toy env, selecting on a variant where every episode succeeds at once:
    # the evaluations (and so the choice of policy) must come from the selection env.
    config = replace_flat(CONFIG, total_env_steps=240, eval_every_s=1e-3, eval_during_episodes=4)
    result = train.run_training(PointToTarget(), config, tmp_path / "s", env_name="toy", progress=False,
                                select_env=PointToTarget(tolerance=100.0))
    assert len(result["eval_curve"]["success_rate"]) >= 2
    assert all(r == 1.0 for r in result["eval_curve"]["success_rate"])
    card = json.loads((tmp_path / "s" / "policy.json").read_text())
    assert card["selection_success_rate"] == 1.0 and card["selection_episodes"] == 4
    assert result["final_success_rate"] is None  # eval_episodes 0: the training env is not evaluated


def test_time_budget_stops_training(tmp_path):
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "t", *_flags(SMALL)]
    proc = _cli(*flags, "--total-env-steps", "100000000", "--time-budget-s", "3", "--result-json", str(tmp_path / "r.json"))
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert 3.0 <= result["wall_clock_s"] < 60.0 and result["env_steps"] < 100000000
