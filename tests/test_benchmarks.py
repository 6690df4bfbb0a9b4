"""Every benchmark command runs (issue 23): each one's ``main(argv)`` at a tiny size, in-process.

The benchmarks compile the env step (and the trainer) like the GPU calls do, so a broken
config call or a renamed field fails here rather than on a lent machine.  The envs are built
once for the file (building one takes seconds; ``make_env`` is memoised on its config), and
the ``make bench`` test, in a subprocess, flies one camera only: what each camera and brute force
give is the in-process test's.  They are ``slow`` (``make test`` runs them, ``make test-fast``
does not): experiments/ stays out of the fast set.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import subprocess
from pathlib import Path

import pytest

import xuav_jax.sim.env as env_module
from experiments import bench_env, bench_sac, profile_step

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # research scripts at a tiny size (experiments/ stays out of the fast set)

ROOT = Path(__file__).resolve().parents[1]
TINY_BENCH = ["--envs", "2", "--scan", "2", "--min-seconds", "0"]
_ENVS: dict = {}
_make_env = env_module.make_env


@pytest.fixture
def shared_envs(monkeypatch, suburban_env):
    """``make_env`` memoised on its config for the benchmarks (the session's suburban env included)."""
    _ENVS.setdefault(suburban_env.config, suburban_env)

    def make_env(config="suburban", **kw):
        if isinstance(config, str) and not kw:
            config = env_module.EnvConfig(scene=config)
        if not isinstance(config, env_module.EnvConfig) or kw:
            return _make_env(config, **kw)
        if config not in _ENVS:
            _ENVS[config] = _make_env(config)
        return _ENVS[config]

    for mod in (env_module, bench_env, profile_step):
        monkeypatch.setattr(mod, "make_env", make_env)


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def _check_cameras(result: dict, cameras=("exact", "rays")) -> None:
    assert result["device"] and result["settings"]["scan"] == 2
    assert result["settings"]["cameras"] == list(cameras)
    assert list(result["cameras"]) == list(cameras)
    for c in cameras:
        rows = result["cameras"][c]
        assert [r["num_envs"] for r in rows] == [2] and rows[0]["camera"] == c
        assert _positive(rows[0]["env_steps_per_s"]) and rows[0]["timed_env_steps"] >= 4
        assert _positive(result["best_by_camera"][c])
    assert result["culled"] == result["cameras"][cameras[0]]
    assert _positive(result["ratio_to_first_camera"][cameras[1]]["2"])


def test_bench_env_times_both_cameras_side_by_side_then_brute_force(shared_envs, tmp_path, capsys):
    """``make bench``'s default: the culled exact camera, the culled rays, then brute force at the same env count."""
    out = tmp_path / "bench_env.json"
    assert bench_env.main(TINY_BENCH + ["--bruteforce-envs", "2", "--out", str(out)]) == 0  # default: --cameras exact,rays
    result = json.loads(out.read_text())
    _check_cameras(result)
    (bf,) = result["bruteforce"]
    assert bf["num_envs"] == 2 and _positive(bf["env_steps_per_s"]) and _positive(result["speedup_same_envs"]["2"])
    printed = capsys.readouterr().out
    assert printed.index("culled exact") < printed.index("culled rays") < printed.index("brute force")
    assert f"wrote {out}" in printed


def test_bench_sac_times_updates(shared_envs, tmp_path):
    out = tmp_path / "sub" / "bench_sac.json"
    assert bench_sac.main(["--batch-sizes", "8", "--num-envs", "2", "--updates", "1", "--calls", "1",
                           "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["device"] and result["settings"]["num_envs"] == 2
    (row,) = result["rows"]
    assert row["batch_size"] == 8 and all(_positive(row[k]) for k in ("updates_per_s", "ms_per_update", "samples_per_s"))


def test_profile_step_times_each_part(shared_envs, tmp_path):
    out = tmp_path / "profile_step.json"
    assert profile_step.main(["--envs", "2", "--scan", "2", "--min-seconds", "0", "--selection", "first",
                              "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["device"] and result["camera"] == "exact"
    (row,) = result["rows"]
    parts = {"full[first]", "depth[first]", "cull[first]", "physics", "nearest_obstacle"}
    assert parts <= set(row) and all(_positive(row[p]["env_steps_per_s"]) for p in parts)


def _help(module) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit) as e:
        module.main(["--help"])
    assert e.value.code == 0
    return buf.getvalue()


def test_gpu_call_benchmark_flags_exist():
    """Every flag a GPU call (experiments/gpu_calls/*.sh) passes to a benchmark command is one it has."""
    modules = {"bench_env": bench_env, "bench_sac": bench_sac, "profile_step": profile_step}
    helps = {}
    checked = []
    for script in sorted((ROOT / "experiments" / "gpu_calls").glob("*.sh")):
        text = script.read_text().replace("\\\n", " ")
        for name, args in re.findall(r"-m experiments\.(\w+)([^>|\n]*)", text):
            if name not in modules:
                continue
            helptext = helps.setdefault(name, _help(modules[name]))
            for flag in re.findall(r"(?<!\S)(--[a-z][\w-]*)", args):
                assert flag in helptext, f"{script.name}: {name} has no {flag}"
            if name == "bench_env":
                assert "--cameras exact,rays" in args, script.name
            checked.append((script.name, name))
    assert any(name == "bench_env" for _, name in checked), "no GPU call runs bench_env"


def test_make_bench_passes_its_args_to_the_benchmark(tmp_path):
    """``make bench ARGS=...`` runs ``experiments.bench_env`` with the user's arguments, as a user runs
    it (one camera, no brute force: what each camera and brute force give is the in-process test's)."""
    out = tmp_path / "bench.json"
    args = " ".join(TINY_BENCH + ["--cameras", "exact", "--no-bruteforce", "--out", str(out)])
    # -o: take the installed venv as it is (never reinstall into the shared checkout's venv)
    proc = subprocess.run(["make", "-s", "-o", ".venv/.installed", "bench", f"ARGS={args}"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["command"].startswith("python -m experiments.bench_env --envs 2")
    assert result["settings"]["cameras"] == ["exact"] and result["bruteforce"] == []
    (row,) = result["cameras"]["exact"]
    assert row["num_envs"] == 2 and _positive(row["env_steps_per_s"])
    assert "culled exact" in proc.stdout and f"wrote {out}" in proc.stdout
