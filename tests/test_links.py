"""No file outside a run folder is written through it: a symbolic link planted for each file a
run writes is refused in one line and its target is left as it was, before any work (the
folder's check) and at the write itself (the atomic writer, the lock, the logs)."""

import os
import shutil
from pathlib import Path

import pytest

from xuav_jax import files, train
from xuav_jax.sac import run_folder, run_logs
from xuav_jax.sac.run import Run
from xuav_jax.sac.run_folder import RunError

TOY = ["--env", "toy", "--train.num_envs", "8", "--train.iterations_per_call", "10", "--train.replay_capacity", "2000",
       "--train.learning_starts", "64", "--sac.batch_size", "32", "--sac.actor_hidden", "16", "16", "--sac.critic_hidden", "16", "16",
       "--train.eval_episodes", "0", "--train.eval_every_steps", "80", "--train.eval_during_episodes", "5",
       "--train.time_budget_s", "0", "--train.checkpoint_every_s", "0"]
VICTIM = b"a file outside the run folder\n"


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory) -> Path:
    """A toy run of 240 steps that its time budget cut after its first call (80 steps, one
    evaluation): every file a run writes is there, and a resume (no budget) has two calls to go."""
    runs = tmp_path_factory.mktemp("runs")
    assert train.main([*TOY, "--runs-dir", str(runs), "--name", "base", "--train.total_env_steps", "240",
                       "--train.time_budget_s", "0.001"]) == 0
    return runs / "base"


def _events(run: Path) -> str:
    (events,) = run.glob("events.out.tfevents.*")
    return events.name


# every file a run writes, by its path in the run folder
PLANTED = ["checkpoint.msgpack", "checkpoint.previous.msgpack", "policy.msgpack", "policy.json", "best_policy.msgpack",
           "result.json", "evals.json", "progress.csv", "config.json", "success_vs_time.png", ".lock", "EVENTS",
           "evaluated/policy_0000080.msgpack", "evaluated/policy_0000160.json", "evaluated"]


@pytest.mark.parametrize("name", PLANTED)
@pytest.mark.parametrize("resume", [True, False], ids=["resume", "fresh"])
def test_a_link_in_a_run_folder_is_refused_before_any_work(toy_run, tmp_path, capsys, name, resume):
    run = tmp_path / "runs" / "run"
    shutil.copytree(toy_run, run)
    name = _events(run) if name == "EVENTS" else name
    victim = tmp_path / "outside" / ("folder" if name == "evaluated" else "victim")
    if name == "evaluated":
        victim.mkdir(parents=True)
        (victim / "kept").write_bytes(VICTIM)
        shutil.rmtree(run / name)
    else:
        victim.parent.mkdir()
        victim.write_bytes(VICTIM)
        (run / name).unlink(missing_ok=True)
    os.symlink(victim, run / name)
    argv = [*TOY, "--runs-dir", str(run.parent), "--name", "run", "--train.total_env_steps", "240", *(["--resume"] if resume else [])]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{run / name} is a symbolic link" in err[0], err
    if name == "evaluated":
        assert sorted(p.name for p in victim.iterdir()) == ["kept"] and (victim / "kept").read_bytes() == VICTIM
    else:
        assert victim.read_bytes() == VICTIM
    assert os.path.islink(run / name)


def test_a_link_planted_during_a_run_is_refused_by_the_write(toy_run, tmp_path, capsys, monkeypatch):
    """Past the folder's check (a link planted once the run has started), the writer itself refuses:
    ``evaluated/`` turned into a link to a folder outside; the resumed run's evaluation at 160 steps
    writes nothing there."""
    run = tmp_path / "runs" / "run"
    shutil.copytree(toy_run, run)
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.rmtree(run / "evaluated")
    os.symlink(outside, run / "evaluated")
    monkeypatch.setattr(run_folder, "check_no_links", lambda folder: None)
    monkeypatch.setattr("xuav_jax.sac.run.check_no_links", lambda folder: None)
    argv = [*TOY, "--runs-dir", str(run.parent), "--name", "run", "--train.total_env_steps", "240", "--resume"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{run / 'evaluated'} is a symbolic link" in err[0], err
    assert list(outside.iterdir()) == []


# --- each writer --------------------------------------------------------------------------------


def _victim(tmp_path: Path) -> Path:
    victim = tmp_path / "outside" / "victim"
    victim.parent.mkdir(exist_ok=True)
    victim.write_bytes(VICTIM)
    return victim


def test_the_atomic_writer_replaces_no_link_and_follows_none_below_its_folder(tmp_path):
    victim = _victim(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    os.symlink(victim, run / "result.json")
    with pytest.raises(files.OutputError, match="result.json: it is a symbolic link"):
        files.atomic_write_bytes(run / "result.json", b"{}", within=run)
    os.symlink(victim.parent, run / "seed-1")  # a folder on the way
    with pytest.raises(files.OutputError, match="seed-1 is a symbolic link"):
        files.atomic_write_bytes(run / "seed-1" / "evaluated" / "policy.json", b"{}", within=run)
    assert victim.read_bytes() == VICTIM and sorted(p.name for p in victim.parent.iterdir()) == ["victim"]
    os.symlink(victim, run / "checkpoint.previous.msgpack")  # the previous checkpoint's name
    (run / "checkpoint.msgpack").write_bytes(b"last")
    with pytest.raises(files.OutputError, match="checkpoint.previous.msgpack: it is a symbolic link"):
        files.atomic_write_bytes(run / "checkpoint.msgpack", b"next", keep_previous=run / "checkpoint.previous.msgpack")
    assert victim.read_bytes() == VICTIM and (run / "checkpoint.msgpack").read_bytes() == b"last"
    assert not [p for p in run.rglob("*.tmp")]


def test_the_writer_makes_missing_folders_inside_its_folder(tmp_path):
    files.atomic_write_bytes(tmp_path / "run" / "seed-1" / "evaluated" / "p.json", b"{}", within=tmp_path / "run")
    assert (tmp_path / "run" / "seed-1" / "evaluated" / "p.json").read_bytes() == b"{}"


@pytest.mark.parametrize("kind", ["link", "folder", "fifo"])
def test_a_lock_file_that_is_not_a_regular_file_is_refused_in_one_line(tmp_path, kind):
    victim = _victim(tmp_path)
    folder = tmp_path / "run"
    folder.mkdir()
    {"link": lambda p: os.symlink(victim, p), "folder": lambda p: p.mkdir(), "fifo": os.mkfifo}[kind](folder / ".lock")
    with pytest.raises(RunError) as e, Run(tmp_path, "run").locked():
        pass
    assert "\n" not in str(e.value) and f"the lock file {folder / '.lock'}" in str(e.value)
    assert {"link": "symbolic link", "folder": "a folder", "fifo": "not a regular file"}[kind] in str(e.value)
    assert victim.read_bytes() == VICTIM
    assert Run(tmp_path, "run").holder() is None


def test_a_lock_file_the_process_may_not_write_is_refused_in_one_line(tmp_path, monkeypatch):
    """An immutable lock file (``chattr +i``; EPERM, simulated where the file system has no such flag)."""
    import errno
    import subprocess

    folder = tmp_path / "run"
    folder.mkdir()
    lock = folder / ".lock"
    lock.write_text("1\n")
    immutable = subprocess.run(["chattr", "+i", str(lock)], capture_output=True).returncode == 0 if shutil.which("chattr") else False
    try:
        if not immutable:
            real = os.open

            def refused(path, flags, *a, **k):
                if str(path) == str(lock) and flags & (os.O_WRONLY | os.O_RDWR):
                    raise PermissionError(errno.EPERM, "Operation not permitted")
                return real(path, flags, *a, **k)

            monkeypatch.setattr(os, "open", refused)
        with pytest.raises(RunError, match=f"cannot write the lock file {lock}: permission denied$"), Run(tmp_path, "run").locked():
            pass
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(lock)], check=True)
    assert lock.read_text() == "1\n"


def test_the_events_file_is_made_new_never_through_a_link(tmp_path):
    import socket
    import time

    victim = _victim(tmp_path)
    now = int(time.time())
    for t in range(now, now + 5):  # the names of the next seconds
        os.symlink(victim, tmp_path / f"events.out.tfevents.{t:010d}.{socket.gethostname()}.{os.getpid()}")
    with pytest.raises(files.OutputError, match="it is a symbolic link"):
        run_logs.EventsFile(tmp_path)
    assert victim.read_bytes() == VICTIM


def test_the_logs_a_resume_reads_are_read_through_no_link(tmp_path):
    victim = _victim(tmp_path)
    for name in ("progress.csv", "events.out.tfevents.1.host"):
        os.symlink(victim, tmp_path / name)
    with pytest.raises(files.OutputError, match="cannot read .*progress.csv: it is a symbolic link"):
        run_logs.read_progress(tmp_path / "progress.csv")
    with pytest.raises(files.OutputError, match="cannot read .*tfevents.1.host: it is a symbolic link"):
        run_logs.truncate_events(tmp_path / "events.out.tfevents.1.host", 0, within=tmp_path)
    assert victim.read_bytes() == VICTIM


def test_the_csv_log_is_appended_through_no_link(tmp_path):
    victim = _victim(tmp_path)
    os.symlink(victim, tmp_path / "progress.csv")
    with pytest.raises(files.OutputError, match="it is a symbolic link"):
        files.open_regular(tmp_path / "progress.csv", os.O_WRONLY | os.O_APPEND)
    assert victim.read_bytes() == VICTIM
