"""experiments.scaling: the arithmetic and the argument errors (no subprocess, no training)."""

import pytest

from experiments import scaling

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # a research script end to end at a tiny size (experiments/ stays out of the fast set)


def test_efficiency_is_throughput_over_n_times_one_device():
    base, eff = scaling.efficiency({1: 100.0, 2: 190.0, 4: 360.0, 8: 640.0})
    assert base == 1
    assert eff == pytest.approx({1: 1.0, 2: 0.95, 4: 0.9, 8: 0.8})


def test_efficiency_without_one_device_uses_the_smallest_and_skips_missing():
    base, eff = scaling.efficiency({2: 200.0, 4: 300.0, 8: None, 16: float("nan")})
    assert base == 2
    assert eff == pytest.approx({2: 1.0, 4: 0.75})
    assert scaling.efficiency({1: None}) == (None, {})


def test_first_reaching_95():
    curve = {"wall_clock_s": [25.0, 50.0, 75.0], "env_steps": [10, 20, 30], "success_rate": [0.5, 0.95, 1.0]}
    assert scaling.first_reaching(curve) == (50.0, 20)
    assert scaling.first_reaching({**curve, "success_rate": [0.5, 0.9, 0.94]}) == (None, None)
    assert scaling.first_reaching({"wall_clock_s": [], "env_steps": [], "success_rate": []}) == (None, None)


def test_steady_rates_skip_warmup_and_first_update_call():
    # 100 env steps per call; updates start in the third call (the first with updates is dropped)
    rows = [{"updates": u, "steps_per_s": s} for u, s in [(0, 5), (0, 50), (40, 20), (80, 50), (120, 100)]]
    out = scaling.steady_rates(rows, steps_per_call=100, batch_size=64)
    assert out["steady_calls"] == 2
    assert out["steady_env_steps_per_s"] == 75.0
    # each call: 40 updates at 0.5 and 1.0 calls/s -> 20 and 40 updates/s
    assert out["steady_updates_per_s"] == 30.0
    assert out["steady_samples_per_s"] == 30.0 * 64
    assert scaling.steady_rates(rows[:3], 100, 64)["steady_updates_per_s"] is None


def test_train_flags_scale_with_devices_and_keep_replay_a_multiple_of_envs():
    flags, sizes = scaling.train_flags(8, 300, 25, envs_per_device=1024, batch_per_device=4096, replay_per_device=2_097_152)
    assert sizes == {"num_envs": 8192, "batch_size": 32768, "replay_capacity": 8 * 2_097_152}
    _, sizes = scaling.train_flags(2, 20, 8, envs_per_device=24, batch_per_device=64, replay_per_device=1000)
    assert sizes["replay_capacity"] % sizes["num_envs"] == 0 and sizes["replay_capacity"] >= 2000
    assert "--total-env-steps" in flags and "--time-budget-s" in flags


@pytest.mark.parametrize("argv, message", [
    (["--devices", "0"], "integers >= 1"),
    (["--devices", "1,two"], "comma-separated integers"),
    (["--envs-per-device", "x"], "--envs-per-device must be an integer >= 1"),
    (["--train-budget-s", "-1"], "--train-budget-s must be a finite number > 0"),
    (["--preset", "tpu"], "unknown preset"),
    (["--envs-per-device", "64", "--min-envs-per-device", "128"], "--min-envs-per-device"),
    (["--bogus"], "unrecognized arguments"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        scaling.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_merge_keeps_other_counts_and_refuses_other_settings():
    settings = {k: 1 for k in scaling.MERGE_KEYS}
    old = {**settings, "device_count": 8, "invocations": ["a"], "note": "n",
           "per_devices": [{"devices": 1, "env": {}}, {"devices": 2, "env": {"old": True}}]}
    new = {**settings, "device_count": 2, "invocations": [], "per_devices": [{"devices": 2, "env": {}}]}
    scaling.merge_previous(new, old, todo=[2])
    assert sorted(r["devices"] for r in new["per_devices"]) == [1, 2]
    assert all("old" not in r["env"] for r in new["per_devices"])
    assert new["invocations"] == ["a"] and new["note"] == "n" and new["device_count"] == 8
    with pytest.raises(ValueError, match="preset"):
        scaling.merge_previous({**new, "preset": "cpu"}, old, todo=[2])
