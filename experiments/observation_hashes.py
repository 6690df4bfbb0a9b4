"""Hashes (sha256, 16 hex digits) of the start tables and of reset/step observations, rewards, dones and terminal
observations under AutoReset (32 envs, 120 random-action steps, max_steps 50: every env ends two episodes), for the
suburban and urban defaults, and of the tables of the cpu preset env and a rays env: run on two checkouts, equal
hashes mean bit-equal numbers.

    python experiments/observation_hashes.py OUT.json
"""
import dataclasses, hashlib, sys, json
import jax, jax.numpy as jnp, numpy as np
from xuav_jax import tree, config as cfgmod
from xuav_jax.sim.env import EnvConfig, make_env
from xuav_jax.sim.wrappers import AutoReset

def h(x):
    return hashlib.sha256(np.ascontiguousarray(np.asarray(x)).tobytes()).hexdigest()[:16]

out = {}
configs = {"suburban": EnvConfig(), "urban": EnvConfig(scene="urban"),
           "cpu_preset": cfgmod.preset("cpu").env,
           "rays": tree.replace(EnvConfig(heading_table=90, goal_table=360), "camera.method", "rays")}
for name, c in configs.items():
    env = make_env(c)
    out[name + "/tables"] = {f.name: h(getattr(env.starts, f.name)) for f in dataclasses.fields(env.starts)}
    print(name, "tables", flush=True)
    if name not in ("suburban", "urban"):
        continue
    keys = jax.random.split(jax.random.PRNGKey(3), 32)
    short = env.with_config(tree.replace(env.config, "max_steps", 50))
    ar = AutoReset(short)
    step = jax.jit(jax.vmap(ar.step))
    s = jax.jit(jax.vmap(ar.reset))(keys)
    out[name + "/reset_obs"] = h(s.obs)
    rk = jax.random.PRNGKey(7)
    obs, rew, done, term = [], [], [], []
    for t in range(120):
        rk, k = jax.random.split(rk)
        a = jax.random.uniform(k, (32, 2), minval=-1, maxval=1)
        s = step(s, a)
        obs.append(np.asarray(s.obs)); rew.append(np.asarray(s.reward)); done.append(np.asarray(s.done)); term.append(np.asarray(s.info["terminal_obs"]))
    out[name + "/autoreset"] = [h(np.stack(obs)), h(np.stack(rew)), h(np.stack(done)), h(np.stack(term)), int(np.stack(done).sum())]
    print(name, out[name + "/autoreset"], flush=True)
json.dump(out, open(sys.argv[1], "w"), indent=1)
