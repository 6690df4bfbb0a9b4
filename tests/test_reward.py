"""Each term of the paper's reward, eqs. (1)-(5), against hand-computed values."""

import math

import numpy as np
import pytest

from xuav_jax.sim import reward
from xuav_jax.sim.reward import RewardConfig

CFG = RewardConfig()


def test_r_dist_eq3():
    # delta = 1: moving from 100 m to 99.2 m of a 120 m start distance.
    assert float(reward.r_dist(100.0, 99.2, 120.0, CFG)) == pytest.approx(0.8 / 120.0)
    cfg = RewardConfig(delta=0.99)
    assert float(reward.r_dist(100.0, 99.2, 120.0, cfg)) == pytest.approx((99.0 - 99.2) / 120.0)


def test_r_pos_eq4():
    assert float(reward.r_pos(110.0, 120.0, CFG)) == 0.0  # closer than at the start
    assert float(reward.r_pos(130.0, 120.0, CFG)) == pytest.approx(10.0 / 20.0)
    assert float(reward.r_pos(500.0, 120.0, CFG)) == 1.0  # saturates


def test_r_obs_eq5():
    assert float(reward.r_obs(1.0, CFG)) == pytest.approx(1.0)  # at d_crash
    assert float(reward.r_obs(5.5, CFG)) == pytest.approx(1.0 - 4.5 / 9.0)
    assert float(reward.r_obs(9.99, CFG)) == pytest.approx(1.0 - 8.99 / 9.0, abs=1e-6)
    assert float(reward.r_obs(10.0, CFG)) == 0.0  # only within 10 m
    assert float(reward.r_obs(0.5, CFG)) == 1.0  # clipped


def test_r_act_and_r_yaw():
    assert float(reward.r_act(math.radians(40.0), CFG)) == pytest.approx(0.5)
    assert float(reward.r_act(-math.radians(80.0), CFG)) == pytest.approx(1.0)
    assert float(reward.r_yaw(math.radians(45.0), CFG)) == pytest.approx(0.5)
    assert float(reward.r_yaw(-math.pi, CFG)) == pytest.approx(2.0)  # 180 deg / 90


def test_continuous_reward_eq2():
    d_prev, d_now, d0, d_obs, w, err = 100.0, 99.5, 120.0, 6.0, math.radians(20.0), math.radians(-30.0)
    expected = (CFG.alpha1 * 0.5 / 120.0 - CFG.alpha2 * 0.0 - CFG.alpha3 * (1 - 5.0 / 9.0)
                - CFG.alpha4 * 0.25 - CFG.alpha5 * (30.0 / 90.0))
    got = float(reward.continuous_reward(d_prev, d_now, d0, d_obs, w, err, CFG))
    assert got == pytest.approx(expected, rel=1e-5)


def test_terminal_rewards_eq1():
    r_c = np.float32(0.3)
    assert float(reward.reward(True, False, False, r_c, CFG)) == 10.0
    assert float(reward.reward(False, True, False, r_c, CFG)) == -20.0
    assert float(reward.reward(False, False, True, r_c, CFG)) == -10.0
    assert float(reward.reward(False, False, False, r_c, CFG)) == pytest.approx(0.3)
    assert float(reward.reward(True, True, False, r_c, CFG)) == -20.0  # a crash dominates
