"""``python -m xuav_jax.train``: the NaN guard, bad inputs, --help, reproducibility, stopped runs resumed."""

import csv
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

from xuav_jax import train, tree
from xuav_jax.config import PRESETS, Config
from xuav_jax.sac import (
    CheckpointError,
    load_checkpoint,
    load_policy,
    make_trainer,
    read_checkpoint_meta,
    save_checkpoint,
)
from xuav_jax.sac import loop
from xuav_jax.sac.run import Run
from xuav_jax.sac.run_folder import CHECKPOINT
from xuav_jax.sac.toy import PointToTarget

REPO = Path(__file__).resolve().parents[1]
SMALL = {  # 80 env steps per call, updates from the 8th iteration on
    "train.num_envs": 8,
    "train.iterations_per_call": 10,
    "train.updates_per_iteration": 1,
    "train.replay_capacity": 2000,
    "train.learning_starts": 64,
    "sac.batch_size": 32,
    "sac.actor_hidden": (16, 16),
    "sac.critic_hidden": (16, 16),
    "train.checkpoint_every_s": 0.0,
    "train.eval_episodes": 0,
    "train.eval_every_steps": 0,
    "train.time_budget_s": 0.0,
}
CONFIG = tree.replace(PRESETS["cpu"], SMALL)


def _flags(overrides: dict) -> list[str]:
    """The dotted command-line flags of ``{path: value}``."""
    out = []
    for path, value in overrides.items():
        out.append("--" + path)
        out.extend(str(v) for v in value) if isinstance(value, tuple) else out.append(str(value))
    return out


def _raw_state(checkpoint: Path) -> dict:
    """The checkpoint's TrainingState as nested dicts of numpy arrays (no template needed)."""
    from xuav_jax.sac.checkpoint import forget_read, read_checkpoint

    forget_read()
    return read_checkpoint(checkpoint)["state"]


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "xuav_jax.train", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _template(config: Config = CONFIG, env=None):
    """A fresh TrainingState of one seed with the seed axis, as the run folder's checkpoint holds it."""
    return make_trainer(env or PointToTarget(), config.train, config.sac, seed_axis=True).init(jax.random.PRNGKey(0)[None])


def _csv_steps(run: Path) -> list[int]:
    with (run / "progress.csv").open() as f:
        return [int(r["env_steps"]) for r in csv.DictReader(f)]


def _tensorboard_steps(run: Path, tag: str = "updates") -> list[int]:
    """Steps of ``tag``'s points as TensorBoard shows them: every event file in order, a
    ``purge`` marker (SessionLog START with a step) dropping later points, as TensorBoard does."""
    import struct

    from tensorboardX.proto import event_pb2

    steps = []
    for path in sorted(run.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        i = 0
        while i + 12 <= len(data):
            (n,) = struct.unpack("<Q", data[i:i + 8])
            event = event_pb2.Event.FromString(data[i + 12:i + 12 + n])
            i += 12 + n + 4
            if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
                steps = [s for s in steps if s < event.step]
            for v in event.summary.value:
                if v.tag == tag:
                    steps.append(event.step)
    return steps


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
    monkeypatch.setattr("xuav_jax.sac.loop.make_environments", lambda name, config: (NanAfter(nan_from=25), None, "toy"))  # call 3
    argv = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "nan", "--total-env-steps", "800", *_flags(SMALL)]
    assert train.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "non-finite" in err[0] and "env step 160" in err[0], err
    ts, meta = load_checkpoint(tmp_path / "nan" / CHECKPOINT, _template())
    assert meta["env_steps"] == 160
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(ts) if np.issubdtype(np.asarray(x).dtype, np.floating))


def test_same_seed_same_policy_bit_for_bit(tmp_path):
    """A step budget, not wall clock, ends a run and schedules its evaluations: two runs of one
    config give the same parameters and pick the same policy."""
    config = tree.replace(CONFIG, {"train.total_env_steps": 480, "train.eval_every_steps": 160,
                                   "train.eval_during_episodes": 8, "train.eval_episodes": 8})
    results = [Run(tmp_path, f"r{i}").train(config, env_name="toy") for i in (0, 1)]
    a, b = (_raw_state(tmp_path / f"r{i}" / CHECKPOINT) for i in (0, 1))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert results[0]["eval_curve"]["success_rate"] == results[1]["eval_curve"]["success_rate"]
    assert results[0]["eval_curve"]["env_steps"] == [160, 320, 480]
    assert (tmp_path / "r0" / "policy.msgpack").read_bytes() == (tmp_path / "r1" / "policy.msgpack").read_bytes()


def test_evaluations_during_training_fly_the_selection_env(tmp_path, monkeypatch):
    # Training on the toy env, selecting on a variant where every episode succeeds at once:
    # the evaluations (and so the choice of policy) must come from the selection env.
    config = tree.replace(CONFIG, {"train.total_env_steps": 240, "train.eval_every_steps": 80,
                                   "train.eval_during_episodes": 5})
    monkeypatch.setattr(loop, "make_environments", lambda name, config: (PointToTarget(), PointToTarget(tolerance=100.0), "toy"))
    result = Run(tmp_path, "s").train(config, env_name="toy")
    assert len(result["eval_curve"]["success_rate"]) == 3
    assert all(r == 1.0 for r in result["eval_curve"]["success_rate"])
    card = json.loads((tmp_path / "s" / "policy.json").read_text())
    assert card["selection_success_rate"] == 1.0 and card["selection_episodes"] == 5
    assert card["env_steps"] == 240  # ties go to the later policy
    assert result["final_success_rate"] is None  # eval_episodes 0: the training env is not evaluated


def test_policy_card_documents_the_forward_pass(tmp_path, monkeypatch):
    from xuav_jax.flight.policy import numpy_forward
    from xuav_jax.sac import load_policy_params

    config = tree.replace(CONFIG, "train.total_env_steps", 160)
    monkeypatch.setattr(loop, "make_environments", lambda name, config: (PointToTarget(dims=2), None, "toy"))
    Run(tmp_path, "p").train(config, env_name="toy")
    params, card = load_policy_params(tmp_path / "p" / "policy", 4, 2)
    assert card["activation"] == "relu" and "tanh" in card["forward_pass"] and card["actor_hidden"] == [16, 16]
    obs = np.random.default_rng(0).normal(size=(7, 4)).astype(np.float32)
    policy_fn, _ = load_policy(tmp_path / "p" / "policy")
    np.testing.assert_allclose(numpy_forward(jax.device_get(params), obs), np.asarray(policy_fn(obs)), rtol=1e-5, atol=1e-6)


BAD_ARGUMENTS = [
    (["--name", "n" * 300], "a folder name has at most 255"),
    (["--result-json", "n" * 300 + ".json"], "longer than the 255 a file system allows"),
    (["--layouts", "100000"], "layouts must be <= 64"),
    (["--num-envs", "8", "--replay-capacity", "16", "--batch-size", "32"], "train.replay_capacity must be >= sac.batch_size"),
    (["--actor-hidden", "0"], "hidden widths must be >= 1"),
    (["--critic-hidden", "64", "0"], "hidden widths must be >= 1"),
    (["--num-envs", "0"], "num_envs must be >= 1"),
    (["--layouts", "0"], "layouts must be >= 1"),
    (["--num-envs", "many"], "train.num_envs must be an int"),
    (["--train.num_envs", "0"], "num_envs must be >= 1"),
    (["--env.reward.alpha1", "x"], "env.reward.alpha1 must be a float"),
    (["--env.reward.alpha9", "1"], "unrecognized arguments: --env.reward.alpha9"),
    (["--set", "train.num_envs=4", "--sac.batch_size", "0"], "batch_size must be >= 1"),
    (["--env", "suburban"], "argument --env: invalid choice: 'suburban' (choose from 'toy')"),
    (["--scene", "forest"], "scene must be one of: suburban, urban"),
    (["--critic-lr", "nan"], "sac.critic_lr must be a finite number"),
    (["--reward-scale", "inf"], "sac.reward_scale must be a finite number"),
    (["--reward-scale", "-1"], "reward_scale must be > 0"),
    (["--fov-h-deg", "180"], "fov_h_deg must be in (0, 180)"),
    (["--rows-per-cell", "0"], "rows_per_cell and col_groups must be >= 1"),
    (["--set", "env.reward.alpha9=1"], "unknown config field 'env.reward.alpha9'"),
    (["--set", "env.reward.alpha1"], "expected PATH=VALUE"),
    (["--total-env-steps", "100", "--learning-starts", "5000"], "total_env_steps must exceed train.learning_starts"),
    (["--learning-rate", "1"], "unrecognized arguments"),
    (["--eval-every-s", "60"], "unrecognized arguments: --eval-every-s 60"),  # no prefix of --eval-every-steps
    (["--replay-capacity", "1000000000"], "replay buffer(s) of 1,000,000,000 rows need"),
    (["--replay-capacity", "10000000000"], "below 2**31 rows"),
    (["--seed", "99999999999999999999999"], "seed must be in [0, 2**32)"),
    (["--resume"], "--resume needs --name"),
    (["--resume", "--name", "x", "--preset", "cpu"], "--preset cannot be combined with --resume"),
    (["--name", "../escape"], "must be a plain folder name"),
    (["--name", "/abs/path"], "must be a plain folder name"),
    (["--preset", "tpu"], "unknown preset"),
    (["--result-json", "/nonexistent/dir/r.json"], "its folder does not exist"),
    (["--result-json", "/proc/r.json"], "cannot write --result-json /proc/r.json: /proc is not writable"),
    (["--runs-dir", "/proc/runs"], "cannot write to the run folder /proc/runs/toy-"),
    (["--select-scene-seeds", "4"], "needs a scene env"),
    (["--select-scene-seeds", "2"], "select_scene_seeds must be validation layouts"),
]


@pytest.mark.parametrize("argv, message", BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS])
def test_bad_arguments_one_line_exit_2(argv, message, tmp_path, capsys, monkeypatch):
    """One line, exit 2, and nothing created: not in the runs folder, not in the working folder."""
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / CHECKPOINT).write_bytes(b"")
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    assert train.main(["--env", "toy", "--runs-dir", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not (tmp_path.parent / "escape").exists()
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == ["cwd", "x", f"x/{CHECKPOINT}"]


def test_bad_run_folders_and_checkpoints(tmp_path, capsys):
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / CHECKPOINT).write_bytes(b"\x92\xa3not a checkpoint")
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / CHECKPOINT).write_bytes(b"")
    # a checkpoint of a 2-D toy (obs 4, action 2) resumed on the 1-D toy (obs 2, action 1)
    (tmp_path / "mismatch").mkdir()
    ts = _template(env=PointToTarget(dims=2))
    save_checkpoint(tmp_path / "mismatch" / CHECKPOINT, ts, CONFIG, 4, 2, {"env": "toy"})
    with pytest.raises(CheckpointError, match="obs size 4 but the environment has 2"):
        load_checkpoint(tmp_path / "mismatch" / CHECKPOINT, ts, obs_size=2)
    runs = str(tmp_path)
    cases = [
        (["--runs-dir", str(not_a_dir / "sub")], "cannot write to the run folder"),
        (["--runs-dir", runs, "--name", "nothing", "--resume"], "no checkpoint"),
        (["--runs-dir", runs, "--name", "corrupt", "--resume"], "corrupt"),
        (["--runs-dir", runs, "--name", "taken"], "already holds a run"),
        (["--runs-dir", runs, "--name", "mismatch", "--resume"], "obs size 4 but the environment has 2"),
        (["--runs-dir", runs, "--name", "mismatch", "--resume", "--num-envs", "4"], "train.num_envs would change it"),
    ]
    for argv, message in cases:
        assert train.main(["--env", "toy", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], (argv, err)


@pytest.mark.slow
def test_help_lists_every_config_field():
    """Each leaf once, by its dotted path and (names being unique in the tree today) its last name,
    with its docstring; preset values where they differ."""
    import re

    out = subprocess.run([sys.executable, "-m", "xuav_jax.train", "--help"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    short = tree.short_names(Config())
    for leaf in tree.leaves(Config()):
        lines = re.findall(rf"^  --{re.escape(leaf.path)}[ ,].*$", out.stdout, re.M)
        assert len(lines) == 1, (leaf.path, lines)
        alias = "--" + short[leaf.path].replace("_", "-")
        assert f"{alias} " in lines[0] + " " or f"{alias}," in lines[0], (leaf.path, lines)
        assert leaf.doc, f"{leaf.path} has no docstring"
        assert " ".join(leaf.doc.split()[:3]) in " ".join(out.stdout.split()), f"{leaf.path}'s docstring is not shown"
    assert "cpu 720000, gpu 6000000" in " ".join(out.stdout.split())  # preset values shown where they differ


def test_config_flags_by_path_aliases_only_where_unique():
    """A tree where two leaves share a last name: both by path, neither by name; a unique name has
    its alias; flags and --set land in command-line order, the last one winning."""
    import dataclasses

    from xuav_jax import cli

    @dataclasses.dataclass(frozen=True)
    class Part:
        rate: float = 1.0
        """a rate"""

    @dataclasses.dataclass(frozen=True)
    class Root:
        a: Part = Part()
        """one part"""
        b: Part = Part()
        """another part"""
        steps: int = 3
        """steps"""
        sizes: tuple[int, ...] = (4,)
        """sizes"""
        on: bool = False
        """a switch"""

    p = cli.OneLineParser(prog="t")
    cli.add_config_arguments(p, Root(), prefixes=())
    options = p._option_string_actions
    assert {"--a.rate", "--b.rate", "--steps", "--sizes", "--on", "--no-on"} <= set(options)
    assert "--rate" not in options, "a name two leaves share is no alias"
    args = p.parse_args(["--a.rate", "2", "--set", "b.rate=3", "steps=9", "--steps", "5", "--sizes", "1", "2", "--on"])
    assert args.overrides == ["a.rate=2", "b.rate=3", "steps=9", "steps=5", "sizes=1,2", "on=true"]
    assert cli.configured(args, Root()) == Root(a=Part(2.0), b=Part(3.0), steps=5, sizes=(1, 2), on=True)
    assert p.parse_args(["--no-on"]).overrides == ["on=false"]
    with pytest.raises(SystemExit):
        p.parse_args(["--rate", "2"])


# --- stopped runs ----------------------------------------------------------------------------


def _wait_for_checkpoint(proc, ckpt: Path, steps: int, timeout: float = 600.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            try:
                if read_checkpoint_meta(ckpt)["env_steps"] >= steps:
                    return
            except CheckpointError:
                pass
        time.sleep(0.05)
    raise AssertionError(proc.communicate() if proc.poll() is not None else "no checkpoint in time")


@pytest.mark.slow
def test_runs_stopped_by_every_stop_signal_and_sigkill_resume_to_the_same_end(tmp_path):
    """Stopped five ways at random moments and resumed each time, a run ends at its step
    budget with one CSV row and one TensorBoard point per call: no gaps, no duplicates.
    SIGHUP and SIGQUIT checkpoint and exit as SIGTERM does; after SIGKILL the dead process's
    lock on the folder blocks nothing."""
    total = 16000  # the toy trains at thousands of env steps/s: room for five stops
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "k", *_flags(SMALL), "--total-env-steps", str(total)]
    ckpt = tmp_path / "k" / CHECKPOINT
    rng = np.random.default_rng(0)
    stops = []
    for i, sig in enumerate((signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGKILL)):
        proc = _cli(*flags, *(["--resume"] if i else []))
        _wait_for_checkpoint(proc, ckpt, (stops[-1] if stops else 0) + 160)  # this process is in its loop
        time.sleep(float(rng.uniform(0.0, 0.3)))
        os.kill(proc.pid, sig)
        out, err = proc.communicate(timeout=60)
        if sig == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
        else:
            assert proc.returncode == 128 + sig, err
            assert "checkpoint saved" in err and "--resume" in err.splitlines()[-1], err
            assert read_checkpoint_meta(ckpt)["env_steps"] == _csv_steps(tmp_path / "k")[-1], "saved at the stop"
        stops.append(read_checkpoint_meta(ckpt)["env_steps"])
    assert stops == sorted(stops) and stops[-1] < total
    proc = _cli(*flags, "--resume", "--result-json", str(tmp_path / "r.json"))
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["env_steps"] == total and int(np.asarray(_raw_state(ckpt)["env_steps"]).reshape(-1)[0]) == total
    assert len(result["commands"]) == 6 and "--resume" not in result["commands"][0]
    expected = list(range(80, total + 1, 80))
    assert _csv_steps(tmp_path / "k") == expected
    assert _tensorboard_steps(tmp_path / "k") == expected
    assert not list((tmp_path / "k").glob(".*.tmp")), "temp files of killed writes are removed"
    policy_fn, card = load_policy(tmp_path / "k" / "policy", obs_size=2, action_size=1)
    assert card["env_steps"] == total and policy_fn(jnp.zeros((3, 2))).shape == (3, 1)
    # exact resume: the replay buffer, env states and keys were saved, so the run stopped three
    # times ends with the bytes of the same run uninterrupted
    flags[flags.index("k")] = "whole"
    proc = _cli(*flags)
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    assert (tmp_path / "whole" / "policy.msgpack").read_bytes() == (tmp_path / "k" / "policy.msgpack").read_bytes()
    assert read_checkpoint_meta(tmp_path / "whole" / CHECKPOINT)["exact"] is True


@pytest.mark.slow
def test_time_budget_stops_training(tmp_path):
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), "--name", "t", *_flags(SMALL)]
    proc = _cli(*flags, "--total-env-steps", "100000000", "--time-budget-s", "3", "--result-json", str(tmp_path / "r.json"))
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert 3.0 <= result["wall_clock_s"] < 60.0 and result["env_steps"] < 100000000


@pytest.mark.slow
def test_the_same_seed_on_one_core_or_two_gives_the_same_policy_bytes(tmp_path):
    """What the README and the card say reproduces bit for bit: the same seed on the same CPU model
    and XLA flags (pinned by the command), here on one core and on every core, gives the same
    policy file; the card records the CPU (family / model / stepping) and the flags it ran with."""
    flags = ["--env", "toy", "--runs-dir", str(tmp_path), *_flags({**SMALL, "train.eval_episodes": 4}),
             "--total-env-steps", "800", "--seed", "3"]
    one = subprocess.run([sys.executable, "-m", "xuav_jax.train", *flags, "--name", "one"], cwd=REPO, capture_output=True,
                         text=True, timeout=300, preexec_fn=lambda: os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}))
    every = subprocess.run([sys.executable, "-m", "xuav_jax.train", *flags, "--name", "every"], cwd=REPO,
                           capture_output=True, text=True, timeout=300)
    assert one.returncode == 0 and every.returncode == 0, (one.stderr[-1000:], every.stderr[-1000:])
    assert (tmp_path / "one" / "policy.msgpack").read_bytes() == (tmp_path / "every" / "policy.msgpack").read_bytes()
    cards = [json.loads((tmp_path / n / "policy.json").read_text())["machine"] for n in ("one", "every")]
    assert cards[0]["usable_cpus"] == 1 and cards[0]["cpu_id"] == cards[1]["cpu_id"]
    assert all("--xla_cpu_max_isa=AVX2" in c["xla_flags"] for c in cards)
