"""Does the jitted policy's action for one row depend on the batch around it?
``python -m experiments.policy_batch_probe`` compares row 2 of a 100-row batch with the same row
in batches of 1-16 copies, and rows 0-7 alone.  Record: ``experiments/results/explain_flights/``
(``policy_batch_probe.out``; it was run as ``experiments/results/explain_flights/policy_batch_probe.py``).
"""
import jax, jax.numpy as jnp, numpy as np
from xuav_jax.flight import policy as policies
from xuav_jax.flight import recording
pf, _ = policies.load("sac", None)
jp = jax.jit(pf)
rng = np.random.default_rng(0)
obs = rng.uniform(0, 1, (100, 29)).astype(np.float32)
full = np.asarray(jp(obs))
for n in (1, 2, 4, 8, 16):
    sub = np.asarray(jp(np.repeat(obs[2:3], n, 0)))[0]
    print(n, np.array_equal(sub, full[2]), np.abs(sub - full[2]).max())
sub = np.asarray(jp(obs[:8]))
print("first8", np.array_equal(sub, full[:8]))
