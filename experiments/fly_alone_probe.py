"""``flight.table.fly_episodes`` (the env steps one episode alone, the policy sees it at its row
of the evaluation's batch) against the evaluation: ``python -m experiments.fly_alone_probe N K[,K...]``.
Record: ``experiments/results/explain_flights/`` (``fly_alone_probe.out``; it was run as
``experiments/results/explain_flights/fly_alone_probe.py``).  ``fly_episodes`` was withdrawn
after this measurement (a087448): the script runs at the commit before it, 65e8026, only.
"""
import sys, time
import numpy as np
from xuav_jax.sim.env import EnvConfig, make_env
from xuav_jax.flight.table import fly_episodes, _run_in_batches
from xuav_jax.flight import policy as policies
import jax
t0 = time.perf_counter()
cfg = EnvConfig(scene="suburban"); env = make_env(cfg); print("env", time.perf_counter() - t0, flush=True)
N = int(sys.argv[1]); which = [int(x) for x in sys.argv[2].split(",")]
t = time.perf_counter(); sub = fly_episodes(cfg, which, N, 0, None, env); print("alone", time.perf_counter() - t, flush=True)
pf, _ = policies.load("sac", None)
class Bar:
    n = 0
    def update(self, d): pass
t = time.perf_counter(); full = _run_in_batches(env, jax.jit(pf), N, 0, 1, Bar()); print("full", time.perf_counter() - t, flush=True)
for j, k in enumerate(which):
    n = int(full["length"][k]); print(k, "length", n, sub["length"][j])
    for f in ("obs", "action", "xy", "yaw"):
        m = n + (1 if f in ("xy", "yaw") else 0)
        a, b = full[f][:m, k], sub[f][:m, j]
        print(k, f, np.array_equal(a, b), float(np.abs(a - b).max()), flush=True)
