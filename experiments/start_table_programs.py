"""How many programs XLA compiles while the env's start tables are built, and how long that takes.

    python -m experiments.start_table_programs

Builds the scene tables and the camera of the default env (suburban), then counts the
compilations JAX logs (``jax_log_compiles``) during ``starts.build_start_tables`` alone and times
it (wall clock, compilation included; a shared machine inflates it).
"""

from __future__ import annotations

import argparse
import logging
import time

import jax
import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.start_table_programs", description=__doc__.split("\n\n")[0])
    p.parse_args(argv)
    compiled = []

    class Count(logging.Handler):
        def emit(self, record):
            if "Finished XLA compilation" in record.getMessage():
                compiled.append(record.getMessage().split(" in ")[0].removeprefix("Finished XLA compilation of "))

    jax.config.update("jax_log_compiles", True)
    logging.getLogger("jax").addHandler(Count())
    from xuav_jax.scenes.layout import WORKSPACE_HALF
    from xuav_jax.scenes.loading import load_model
    from xuav_jax.sim import depth, starts
    from xuav_jax.sim.env import EnvConfig

    c = EnvConfig()
    model = load_model(c.scene, c.scene_seed, None)
    centres = np.zeros((1, 2))
    tables = depth.build_tables(model, c.camera, WORKSPACE_HALF, sample_poses=20000, centres=centres)
    camera = depth.Camera(c.camera, tables, model)
    before, t0 = len(compiled), time.perf_counter()
    jax.block_until_ready(starts.build_start_tables(camera, centres, c.starts, goal_distance=c.goal_distance,
                                                    goal_radius=c.goal_radius, goal_table=c.goal_table,
                                                    heading_table=c.heading_table))
    names = compiled[before:]
    print(f"start tables: {len(names)} compiled programs in {time.perf_counter() - t0:.1f} s: {', '.join(names)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
