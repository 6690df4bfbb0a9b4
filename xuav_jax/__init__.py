"""xuav_jax: explainable RL UAV navigation in JAX/MJX.

Data flow: scenes -> MJCF -> MJX model -> env (depth grid, reward) -> SAC -> policy
-> evaluation rollouts -> explanations.
"""

from xuav_jax import _quiet  # noqa: F401  (silence MJX's warp import prints first)

__version__ = "0.1.0"
