"""Is an evaluation's episode, flown alone, the same flight?  ``python -m experiments.batch_probe N K[,K...]``
flies episodes ``K`` alone (their keys ``split(PRNGKey(0), N)[K]``, the policy on a batch of
those rows) and the ``N``-episode evaluation, and prints per episode whether the observations,
actions and poses are the same bits.  Record: ``experiments/results/explain_flights/``
(``batch_probe.out``; it was run as ``experiments/results/explain_flights/batch_probe.py``).
"""
import time, sys
t0 = time.perf_counter()
import jax, numpy as np
from xuav_jax.sim.env import EnvConfig, make_env
from xuav_jax.flight import policy as policies
from xuav_jax.sim.rollout import run_episodes
print("jax", jax.__version__, jax.config.jax_threefry_partitionable, flush=True)
cfg = EnvConfig(scene="suburban")
t = time.perf_counter(); env = make_env(cfg); print("env build", time.perf_counter() - t, flush=True)
pf, _ = policies.load("sac", None, cfg.contract)
jp = jax.jit(pf)
N = int(sys.argv[1]); want = [int(x) for x in sys.argv[2].split(",")]
keys = jax.random.split(jax.random.PRNGKey(0), N)
t = time.perf_counter(); sub = run_episodes(env, jp, len(want), keys=keys[np.array(want)], record=True); print("sub flight", time.perf_counter() - t, flush=True)
t = time.perf_counter(); sub2 = run_episodes(env, jp, len(want), keys=keys[np.array(want)], record=True); print("sub flight again", time.perf_counter() - t, flush=True)
t = time.perf_counter(); full = run_episodes(env, jp, N, seed=0, record=True); print("full flight", time.perf_counter() - t, flush=True)
for j, k in enumerate(want):
    n = int(full["length"][k]); assert n == sub["length"][j], (n, sub["length"][j])
    for f in ("obs", "action"):
        a, b = full[f][:n, k], sub[f][:n, j]
        print(k, f, np.array_equal(a, b), float(np.abs(a - b).max()))
    for f in ("xy", "yaw"):
        a, b = full[f][:n + 1, k], sub[f][:n + 1, j]
        print(k, f, np.array_equal(a, b))
print("total", time.perf_counter() - t0)
