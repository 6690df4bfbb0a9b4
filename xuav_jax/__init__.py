"""xuav_jax: explainable RL UAV navigation in JAX/MJX.

Data flow: scenes -> MJCF -> MJX model -> env (depth grid, reward) -> SAC -> policy
-> evaluation rollouts -> explanations.
"""

__version__ = "0.1.0"
