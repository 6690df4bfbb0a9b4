"""The env and the policy in other people's tools: Gymnasium and ONNX.

* :mod:`xuav_jax.interop.gymnasium`: ``UavNavEnv`` (a ``gymnasium.Env``, one UAV) and
  ``UavNavVectorEnv`` (a ``gymnasium.vector.VectorEnv``, many UAVs stepped by one jitted
  program), numpy in and out, Gymnasium 1.x next-step autoreset.
* :mod:`xuav_jax.interop.trainers`: what Stable-Baselines3 and skrl need to bootstrap a
  time-limit step from the episode's own final observation (``skrl_time_limits``).
* :mod:`xuav_jax.interop.onnx_export`: the deterministic policy as an ONNX graph
  (``python -m xuav_jax.release export --onnx policy.onnx``).

Nothing here is imported by ``import xuav_jax``: gymnasium, onnx and onnxruntime (the
``interop`` extra of pyproject.toml) are needed only by the module that uses them.
"""
