"""xuav_jax: explainable RL UAV navigation in JAX/MJX.

Data flow: scenes -> MJCF -> MJX model -> env (depth grid, reward) -> SAC -> policy
-> evaluation rollouts -> explanations.
"""

import sys

if sys.argv[:1] == ["-m"]:  # python -m xuav_jax.<command>, while Python imports this package for it
    from xuav_jax import signals as _signals

    _signals.stop_quietly_while_starting()  # SIGINT/SIGTERM during the imports below (seconds): one line
    from xuav_jax import compile_cache as _compile_cache

    # every command: compiled programs kept on disk (xuav_jax.compile_cache), its lines on stderr
    _compile_cache.enable(notify=lambda line: print(f"warning: {line}", file=sys.stderr))

from xuav_jax import _quiet  # noqa: E402,F401  (silence MJX's warp import prints first)

__version__ = "0.1.0"
