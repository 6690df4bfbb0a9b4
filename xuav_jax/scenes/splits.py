"""Which layouts are for what: the one place the training / validation / test split and Table I's
rows are written.

Suburban trains on its committed scene and the generated layouts ``TRAINING_LAYOUT_SEED``,
``TRAINING_LAYOUT_SEED + 1``, ...; a policy is chosen on ``VALIDATION_LAYOUTS``; every table reports
the committed scenes and ``UNSEEN_LAYOUTS`` of both kinds, which nothing trains on or chooses by.
"""

TRAINING_LAYOUT_SEED = 1000
"""generated layouts for training on several (``env.layouts > 1``) use seeds 1000, 1001, ...,
clear of the low seeds the tables report and the validation layouts"""
VALIDATION_LAYOUTS = (4, 5, 6, 7, 8)
"""the generated suburban layouts a run chooses its policy on (``train.select_scene_seeds``)"""
UNSEEN_LAYOUTS = (1, 2, 3)
"""the generated layouts every table reports: never trained on, never used to choose a policy"""
TABLE_ROWS = tuple((scene, seed) for scene in ("suburban", "urban") for seed in (None, *UNSEEN_LAYOUTS))
"""Table I's rows: (scene kind, layout seed; None = the committed scene)"""
PAPER = {"suburban": 0.95, "urban": 0.97}
"""the paper's success rates (Table I): suburban, its training scene, and urban, unseen"""
