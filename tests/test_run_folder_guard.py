"""One writer per run folder, whole checkpoints, writers that leave nothing: the run folder's
lock held by two real processes, a flipped checkpoint byte, a damaged progress.csv, the
atomic writer under every stop signal, a full disk and refused outputs."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from xuav_jax import files, signals
from xuav_jax.sac import checkpoint as ckpt
from xuav_jax.sac.run import Run
from xuav_jax.sac.run_folder import RunError

REPO = Path(__file__).resolve().parents[1]
TOY = ["--env", "toy", "--train.num_envs", "8", "--train.iterations_per_call", "10", "--train.replay_capacity", "2000",
       "--train.learning_starts", "64", "--sac.batch_size", "32", "--sac.actor_hidden", "16", "16", "--sac.critic_hidden", "16", "16",
       "--train.eval_episodes", "0", "--train.eval_every_steps", "0", "--train.time_budget_s", "0",
       "--train.checkpoint_every_s", "0"]


def _train(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "xuav_jax.train", *TOY, *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _holder(seconds: float, folder: Path) -> subprocess.Popen:
    """A process that takes ``folder``'s lock and holds it for ``seconds`` (no JAX: starts in a second)."""
    code = textwrap.dedent(f"""
        import sys, time
        from xuav_jax.sac.run import Run
        with Run({str(folder.parent)!r}, {folder.name!r}).locked():
            print("locked", flush=True)
            time.sleep({seconds})
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.mark.slow
def test_a_held_lock_refuses_naming_the_holder_and_a_dead_one_does_not_block(tmp_path):
    folder = tmp_path / "run"
    holder = _holder(60, folder)
    try:
        with pytest.raises(RunError, match=f"is in use by process {holder.pid}"):
            with Run(tmp_path, "run").locked():
                pass
        assert Run(tmp_path, "run").holder() == holder.pid
    finally:
        holder.kill()  # SIGKILL: no cleanup of any kind
        holder.wait()
    assert (folder / ".lock").read_text().split() == [str(holder.pid)]  # the dead holder's file stays ...
    with Run(tmp_path, "run").locked():  # ... and blocks nothing
        assert (folder / ".lock").read_text().split() == [str(os.getpid())]


@pytest.mark.slow
def test_two_trainings_of_one_folder_one_is_refused_the_other_runs_whole(tmp_path):
    """A second ``train`` on the folder, fresh or ``--resume``, is refused in one line naming the
    first (paused meanwhile), before any work; the first ends with the bytes of a run nobody disturbed."""
    steps = ["--train.total_env_steps", "48000"]
    first = _train("--runs-dir", str(tmp_path), "--name", "shared", *steps)
    lock, ckpt_path = tmp_path / "shared" / ".lock", tmp_path / "shared" / ckpt.CHECKPOINT
    deadline = time.time() + 300
    while not (lock.is_file() and ckpt_path.is_file()) and first.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    assert first.poll() is None, first.communicate()
    os.kill(first.pid, signal.SIGSTOP)  # paused, holding the folder: it cannot end before both refusals, however loaded
    try:
        for extra in ([], ["--resume"]):
            t0 = time.time()
            second = subprocess.run([sys.executable, "-m", "xuav_jax.train", *TOY, "--runs-dir", str(tmp_path), "--name",
                                     "shared", *steps, *extra], cwd=REPO, capture_output=True, text=True, timeout=300)
            err = second.stderr.strip().splitlines()
            assert second.returncode == 2 and len(err) == 1, (extra, second.stderr)
            assert f"in use by process {first.pid}" in err[0], err
            assert time.time() - t0 < 120
    finally:
        os.kill(first.pid, signal.SIGCONT)
    out, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    alone = subprocess.run([sys.executable, "-m", "xuav_jax.train", *TOY, "--runs-dir", str(tmp_path), "--name", "alone", *steps],
                           cwd=REPO, capture_output=True, text=True, timeout=600)
    assert alone.returncode == 0, alone.stderr
    for name in ("policy.msgpack", "evals.json"):
        a, b = tmp_path / "shared" / name, tmp_path / "alone" / name
        assert a.is_file() == b.is_file()
        if a.is_file():
            assert a.read_bytes() == b.read_bytes(), name
    columns = lambda p: [line.split(",")[:4] for line in p.read_text().splitlines()]  # noqa: E731  (seed .. updates)
    assert columns(tmp_path / "shared" / "progress.csv") == columns(tmp_path / "alone" / "progress.csv")


def _toy_checkpoints(folder: Path, saves: int = 2):
    import jax

    from tests.test_train_cli import CONFIG, _template

    ts = _template()
    for i in range(saves):
        ts = ts.replace(env_steps=jax.numpy.asarray(ts.env_steps) + 80 * (i + 1))
        ckpt.save_checkpoint(folder / ckpt.CHECKPOINT, ts, CONFIG, 2, 1, {"env": "toy"})
    return ts


def test_a_flipped_checkpoint_byte_is_refused_and_the_previous_offered(tmp_path):
    _toy_checkpoints(tmp_path)
    path, previous = tmp_path / ckpt.CHECKPOINT, ckpt.previous_checkpoint(tmp_path / ckpt.CHECKPOINT)
    assert previous.is_file() and ckpt.read_checkpoint_meta(previous)["env_steps"] == 80
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))
    ckpt.forget_read()
    with pytest.raises(ckpt.CheckpointError) as e:
        ckpt.read_checkpoint_meta(path)
    line = str(e.value)
    assert "\n" not in line and "do not match its SHA-256" in line
    assert f"the previous checkpoint {previous} (env step 80) is whole: mv {previous} {path}" in line


def test_a_flipped_byte_refuses_resume_in_one_line(tmp_path, capsys):
    from xuav_jax import train

    (tmp_path / "run").mkdir()
    _toy_checkpoints(tmp_path / "run")
    path = tmp_path / "run" / ckpt.CHECKPOINT
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x01
    path.write_bytes(bytes(data))
    ckpt.forget_read()
    assert train.main(["--runs-dir", str(tmp_path), "--name", "run", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SHA-256" in err[0] and "previous checkpoint" in err[0], err


TRACES = ["checkpoint.msgpack", "checkpoint.previous.msgpack", "progress.csv", "events.out.tfevents.1.host", "result.json",
          "policy.msgpack", "policy.json", "best_policy.msgpack", "evals.json", "config.json", "evaluated/policy_0000080.json",
          "seed-3/result.json", "progress.csv.damaged-1"]


@pytest.mark.parametrize("trace", TRACES)
def test_a_fresh_run_refuses_any_trace_of_an_earlier_run(tmp_path, capsys, trace):
    """Any file of a run (either checkpoint, the logs, the result, a policy) makes a fresh start
    refuse in one line naming --resume or another --name, and leaves every file as it was."""
    from xuav_jax import train

    run = tmp_path / "runs" / "run"
    (run / trace).parent.mkdir(parents=True)
    (run / trace).write_bytes(b"an earlier run's file")
    assert train.main([*TOY, "--runs-dir", str(run.parent), "--name", "run", "--train.total_env_steps", "80"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "choose another --name" in err[0] and trace.split("/")[0] in err[0], err
    if trace == ckpt.CHECKPOINT:
        assert "already holds a run" in err[0] and "pass --resume" in err[0]
    else:
        assert "holds files of an earlier run" in err[0]
    assert sorted(str(p.relative_to(run)) for p in run.rglob("*")) == sorted({trace, *[str(q) for q in Path(trace).parents][:-1]})
    assert (run / trace).read_bytes() == b"an earlier run's file"


def test_a_folder_that_lost_its_checkpoint_offers_the_previous_one(tmp_path, capsys):
    """The issue's case: ``checkpoint.msgpack`` gone, the previous checkpoint and the logs there: a
    fresh run would destroy them; it is refused, and the refusal offers the previous checkpoint."""
    from xuav_jax import train

    run = tmp_path / "run"
    run.mkdir()
    _toy_checkpoints(run)
    (run / "progress.csv").write_bytes(b"rows\n")
    (run / ckpt.CHECKPOINT).unlink()
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    for resume in ([], ["--resume"]):
        assert train.main([*TOY, "--runs-dir", str(tmp_path), "--name", "run", *resume]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"mv {run / 'checkpoint.previous.msgpack'} {run / ckpt.CHECKPOINT}" in err[0], err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_a_run_that_may_resume_or_start_refuses_traces_without_a_checkpoint(tmp_path):
    """``resume="if-checkpoint"`` (``release seeds``): a checkpoint is resumed, an empty folder
    started, and a folder with a run's files but no checkpoint refused."""
    from tests.test_train_cli import CONFIG

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "result.json").write_text("{}")
    with pytest.raises(RunError, match="holds files of an earlier run .result.json. but no checkpoint.msgpack"):
        Run(tmp_path, "run").train(CONFIG, env_name="toy", resume="if-checkpoint")
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["result.json"]


def _row(step: int) -> str:
    from xuav_jax.sac.run_folder import CSV_FIELDS

    return ",".join(str(step if f in ("iteration", "env_steps") else 0.5 if f == "success_rate" else 0) for f in CSV_FIELDS)


@pytest.mark.parametrize("damage, damaged", [
    (b"0,1,2,3,garbage\xff\xfe\n", [4]),  # stray bytes on a line of their own: damage, kept aside on resume
    (b"\x00\x01\x02", [4]),  # not the start of a row: damage
    (_row(3).encode()[:25], []),  # the start of a row, cut: a write a kill interrupted
    (b"", []),
])
def test_a_damaged_progress_csv_reads_its_whole_rows_and_names_its_damaged_lines(tmp_path, damage, damaged):
    from xuav_jax.sac.run_logs import CSV_FIELDS, read_progress

    good = ",".join(CSV_FIELDS) + "\r\n" + "".join(_row(i) + "\r\n" for i in (1, 2))
    (tmp_path / "progress.csv").write_bytes(good.encode() + damage)
    rows, found = read_progress(tmp_path / "progress.csv")
    assert [int(r["env_steps"]) for r in rows] == [1, 2] and found == damaged


def test_a_progress_csv_of_another_header_reads_no_row(tmp_path):
    from xuav_jax.sac.run_logs import read_progress

    (tmp_path / "progress.csv").write_bytes(b"\x89PNG\r\n\x1a\n binary")
    assert read_progress(tmp_path / "progress.csv") == ([], None)


WRITER = textwrap.dedent("""
    import os, sys, time
    from xuav_jax import files, signals
    real = os.fsync
    def slow(fd):
        print("writing", flush=True)
        time.sleep(3)
        real(fd)
    os.fsync = slow
    with signals.Stopper("stopped"):
        files.atomic_write_bytes(sys.argv[1], b"x" * 1_000_000)
        print("written", flush=True)
        time.sleep(30)
""")


@pytest.mark.slow
@pytest.mark.parametrize("sig", signals.SIGNALS, ids=[signal.Signals(s).name for s in signals.SIGNALS])
def test_a_stop_during_a_write_leaves_the_whole_file_and_no_temp(tmp_path, sig):
    """Every stop signal while the one writer writes: it finishes the file, then exits 128 + signal
    in one line; no ``.*.tmp`` is left (every command writes through it)."""
    target = tmp_path / "out" / "figure.png"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, (proc.returncode, err)
    assert len(err.strip().splitlines()) == 1 and signal.Signals(sig).name in err
    assert target.read_bytes() == b"x" * 1_000_000
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["figure.png", "out"]


def test_a_full_disk_is_one_line_and_leaves_no_temp_and_no_folder(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(files.OutputError, match="cannot write .*: the disk is full"):
        files.atomic_write_bytes(tmp_path / "new" / "deeper" / "x.json", b"{}")
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_is_found_before_training(tmp_path, monkeypatch, capsys):
    import shutil
    from collections import namedtuple

    from xuav_jax import train

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10 << 30, 10 << 30, 4096))
    assert train.main([*TOY, "--runs-dir", str(tmp_path / "runs"), "--name", "x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "4,096 bytes free" in err[0] and "free some space" in err[0], err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("make, message", [
    (lambda p: os.mkfifo(p), "not a regular file"),
    (lambda p: p.mkdir(), "it is a folder"),
    (lambda p: os.symlink(p.parent / "nowhere", p), "it is a symbolic link"),
    (lambda p: (p.with_name("real").write_bytes(b"real"), os.symlink(p.with_name("real"), p)), "it is a symbolic link"),
])
def test_writers_replace_only_regular_files(tmp_path, make, message):
    target = tmp_path / "target"
    make(target)
    with pytest.raises(files.OutputError, match=message):
        files.atomic_write_bytes(target, b"data")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert not (tmp_path / "real").exists() or (tmp_path / "real").read_bytes() == b"real"


def test_device_nodes_are_never_replaced():
    before = os.stat("/dev/null")
    with pytest.raises(files.OutputError, match="not a regular file"):
        files.atomic_write_bytes("/dev/null", b"data")
    assert os.stat("/dev/null").st_rdev == before.st_rdev and not Path("/dev/null").is_file()


def test_long_names_keep_their_temp_names_within_the_limit(tmp_path):
    name = "n" * files.NAME_MAX
    files.atomic_write_bytes(tmp_path / name, b"ok")
    assert (tmp_path / name).read_bytes() == b"ok"
    with pytest.raises(files.OutputError, match="longer than the 255"):
        files.atomic_write_bytes(tmp_path / (name + "x"), b"no")


@pytest.mark.slow
@pytest.mark.end_to_end
def test_every_trained_policy_in_the_repository_passes_the_load_check():
    """The bounds are far above what training gives: every committed policy loads."""
    tracked = subprocess.run(["git", "ls-files", "*.msgpack"], cwd=REPO, capture_output=True, text=True).stdout.split()
    for path in (REPO / p for p in tracked):
        if not path.with_suffix(".json").is_file():
            continue
        params, _ = ckpt.load_policy_params(path)
        largest = max(float(np.abs(np.asarray(x)).max()) for x in __import__("jax").tree_util.tree_leaves(params))
        assert largest < ckpt.MAX_WEIGHT / 100
