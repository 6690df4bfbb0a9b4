"""Procedural scenes -> MJCF.  ``python -m xuav_jax.scenes --help``."""

from __future__ import annotations

from xuav_jax.scenes import suburban, urban
from xuav_jax.scenes.layout import SCENE_KINDS, Layout, Primitive, tiled
from xuav_jax.scenes.mjcf import layout_to_xml

_GENERATORS = {"suburban": suburban.generate, "urban": urban.generate}


def generate(kind: str, seed: int) -> Layout:
    """The layout of scene ``kind`` for ``seed``; the same pair always gives the same layout."""
    if kind not in _GENERATORS:
        raise ValueError(f"unknown scene kind {kind!r}; valid kinds: {', '.join(SCENE_KINDS)}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return _GENERATORS[kind](seed)


def scene_xml(kind: str, seed: int) -> str:
    """MJCF text of scene ``kind`` with ``seed``."""
    cmd = f"python -m xuav_jax.scenes --kind {kind} --seed {seed}"
    return layout_to_xml(generate(kind, seed), command=cmd)


def tiled_scene_xml(kind: str, seeds: list[int]):
    """MJCF text of the layouts of ``seeds`` side by side, and the tile centres (n, 2)."""
    layout, centres = tiled([generate(kind, s) for s in seeds])
    return layout_to_xml(layout, command=f"xuav_jax.scenes.tiled_scene_xml({kind!r}, {list(seeds)})"), centres


__all__ = ["SCENE_KINDS", "Layout", "Primitive", "generate", "scene_xml", "tiled_scene_xml"]
