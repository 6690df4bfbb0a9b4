"""Scene files -> MuJoCo models: the committed scenes (package data), generated layouts, MJCF files.

The committed scenes and the shipped policy live in the package (``xuav_jax/assets/``), found
through :mod:`importlib.resources`, so a non-editable install works from any folder.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

from xuav_jax._quiet import mujoco
from xuav_jax.errors import UserError
from xuav_jax.scenes import scene_xml, tiled_scene_xml
from xuav_jax.scenes.layout import SCENE_KINDS


class SceneError(UserError):
    """A scene that cannot be loaded or used (unknown kind, missing or malformed MJCF); one line."""


def assets() -> Path:
    """The package's asset folder (``mjcf/`` scenes, ``policies/`` the shipped policy)."""
    return Path(str(importlib.resources.files("xuav_jax") / "assets"))


def scene_path(kind: str) -> Path:
    """The committed MJCF of scene ``kind``."""
    return assets() / "mjcf" / f"{kind}.xml"


def load_model(scene: str = "suburban", scene_seed: int | None = None, path: str | os.PathLike | None = None):
    """MuJoCo model of a scene: the committed one, a generated seed, or an MJCF file."""
    if path is None and scene not in SCENE_KINDS:
        raise SceneError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENE_KINDS)}")
    try:
        if path is not None:
            if not os.path.isfile(path):
                raise SceneError(f"no such MJCF file: {path}")
            return mujoco.MjModel.from_xml_path(str(path))
        if scene_seed is not None:
            return mujoco.MjModel.from_xml_string(scene_xml(scene, scene_seed))
        return mujoco.MjModel.from_xml_path(str(scene_path(scene)))
    except SceneError:
        raise
    except ValueError as e:  # mujoco's parse errors
        detail = " ".join(str(e).split()) or "parse error"
        raise SceneError(f"malformed MJCF ({path or scene}): {detail}") from None


def load_tiled_model(kind: str, seeds):
    """MuJoCo model of the generated layouts ``seeds`` of ``kind`` side by side, and their centres (n, 2)."""
    if kind not in SCENE_KINDS:
        raise SceneError(f"unknown scene {kind!r}; valid scenes: {', '.join(SCENE_KINDS)}")
    seeds = [int(x) for x in seeds]
    if not seeds:
        raise SceneError("no layouts to tile")
    xml, centres = tiled_scene_xml(kind, seeds)
    return mujoco.MjModel.from_xml_string(xml), centres
