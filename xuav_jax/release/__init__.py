"""Release: what leaves a training run for the record (``python -m xuav_jax.release``, :mod:`.__main__`).

``ship`` makes a finished run's policy the shipped one and writes its card; ``table`` writes
Table I of a policy (``results/table.*``); ``recipe`` scores a recipe's policies, one per
seed, on Table I's rows and writes their table, which ``seeds`` (the seeds trained in one
program) and ``runs`` (the runs ``make train --seed s`` made) fill.  Every row flies a policy
with the camera and env config it was trained with, its scene and layout set by the row.
"""
