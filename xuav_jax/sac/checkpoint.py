"""Checkpoints (full training state) and the exported policy, both flax msgpack, never pickle.

Writes are atomic: the bytes go to a temporary file in the same folder, are fsynced, then
``os.replace``d over the target, so a kill at any moment leaves the previous good file.

* ``save_checkpoint`` / ``load_checkpoint`` / ``read_checkpoint_meta``: a ``TrainingState``
  plus JSON metadata (config, obs/action sizes, whatever the caller adds, e.g. wall clock),
  and any further pytrees of the run (``trees``: the env states, the replay buffer with its
  cursor, the best policies so far), read back by ``load_trees``.  The file is a msgpack
  envelope ``{"format", "sha256", "body"}`` whose ``body`` (the msgpack of the rest) must hash
  to ``sha256``: a flipped byte is refused, never resumed.  Each save keeps the one before it
  as :func:`previous_checkpoint` (a hard link, no copy), which a refusal offers.
* ``export_policy`` / ``load_policy``: the policy alone (actor params + normaliser) as
  ``<path>.msgpack`` and a JSON card ``<path>.json`` beside it.

Every failure a user can cause raises ``CheckpointError`` with a one-line message.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from xuav_jax.errors import UserError
from xuav_jax.files import atomic_write_bytes
from xuav_jax.sac.networks import actor_from_params, policy_apply
from xuav_jax.sim.features import Contract, FeatureLayout
from xuav_jax.tree import to_dict

CHECKPOINT_FORMAT = "xuav_jax.sac.checkpoint/3"
UNSIGNED_FORMAT = "xuav_jax.sac.checkpoint/2"
"""the format before the digest: still read (no digest to check), never written"""
POLICY_FORMAT = "xuav_jax.sac.policy/1"
CHECKPOINT = "checkpoint.msgpack"
"""the checkpoint's file name in a run folder"""
PREVIOUS_SUFFIX = ".previous"
MAX_WEIGHT = 1e3
"""the largest magnitude a policy's weight, bias or normaliser mean may have.  Every version of
every policy file in this repository's history (7) stays below 2.7 in its actor and 0.7 in its
normaliser mean (``experiments/results/policy_weight_bounds.json``, written by
``python -m experiments.policy_weight_bounds``): 1e3 is some 400 times that, and a SAC actor
whose weights reach it has diverged"""
OBS_STD_RANGE = (1e-6, 1e6)
"""the normaliser scales a policy may have (it divides by them; those in the repository: 0.1 .. 0.36)"""


def previous_checkpoint(path) -> Path:
    """Where the checkpoint before ``path``'s is kept: ``checkpoint.previous.msgpack`` beside it."""
    path = Path(path)
    return path.with_name(path.stem + PREVIOUS_SUFFIX + path.suffix)


class CheckpointError(UserError):
    """A missing, corrupt or mismatching checkpoint or policy file (one-line message)."""


class ContractMismatchError(CheckpointError):
    """A policy trained with other input settings than the env's (:class:`~xuav_jax.sim.features.Contract`; one line)."""


class GridMismatchError(ContractMismatchError):
    """A policy trained on another depth grid than the env's (one line naming both)."""


def _read_msgpack(path: Path, what: str) -> dict:
    if not path.is_file():
        raise CheckpointError(f"{what} {path} does not exist")
    try:
        content = serialization.msgpack_restore(path.read_bytes())
    except Exception as e:  # msgpack raises many types on truncated or foreign bytes
        raise CheckpointError(f"{what} {path} is corrupt or not a msgpack file ({type(e).__name__})") from None
    if not isinstance(content, dict):
        raise CheckpointError(f"{what} {path} is corrupt (unexpected content)")
    return content


_opened: dict = {}


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's content, its digest checked (a resume reads it several times: the last
    file read is kept while its size and time stay the same)."""
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    except OSError:
        key = None
    if key is not None and key in _opened:
        return _opened[key]
    try:
        content = _read_msgpack(path, "checkpoint")
    except CheckpointError as e:
        raise CheckpointError(f"{e}{offer_previous(path)}") from None
    if content.get("format") == CHECKPOINT_FORMAT:
        body, digest = content.get("body"), content.get("sha256")
        if not isinstance(body, bytes) or not isinstance(digest, str) or hashlib.sha256(body).hexdigest() != digest:
            raise CheckpointError(f"checkpoint {path} is damaged: its bytes do not match its SHA-256 (a flipped byte or a "
                                  f"cut copy), so it is not resumed{offer_previous(path)}")
        try:
            content = {"format": CHECKPOINT_FORMAT, **serialization.msgpack_restore(body)}
        except Exception as e:
            raise CheckpointError(f"checkpoint {path} is corrupt ({type(e).__name__}){offer_previous(path)}") from None
    elif content.get("format") != UNSIGNED_FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {CHECKPOINT_FORMAT} file{offer_previous(path)}")
    _opened.clear()
    if key is not None:
        _opened[key] = content
    return content


def forget_read() -> None:
    """Drop the checkpoint :func:`_read_checkpoint` keeps (once a resume has restored it)."""
    _opened.clear()


def offer_previous(path: Path, then: str = "resume again") -> str:
    """What a refusal of ``path`` offers: the previous checkpoint, if it is whole (moved over
    ``path``, and ``then``)."""
    previous = previous_checkpoint(path)
    if path.name.endswith(PREVIOUS_SUFFIX + path.suffix) or not previous.is_file():
        return ""
    try:
        meta = read_checkpoint_meta(previous)
    except CheckpointError:
        return f"; the previous checkpoint {previous} is damaged too"
    return (f"; the previous checkpoint {previous} (env step {meta.get('env_steps')}) is whole: "
            f"mv {previous} {path} and {then}")


def _check_sizes(source: str, meta: dict, obs_size: int | None, action_size: int | None) -> None:
    for name, want in (("obs_size", obs_size), ("action_size", action_size)):
        if want is not None and int(meta.get(name, -1)) != int(want):
            raise CheckpointError(
                f"{source} has {name.replace('_', ' ')} {meta.get(name)} but the environment has {want}"
            )


# --- training checkpoints --------------------------------------------------------------------


def save_checkpoint(path, ts, config, obs_size: int, action_size: int, extra: dict | None = None,
                    trees: dict | None = None) -> int:
    """Atomically write ``ts`` (a ``TrainingState``, with or without a seed axis), its metadata
    (``config``: the run's config tree) and the pytrees ``trees`` (name -> pytree, stored leaf
    by leaf) to ``path``; returns the file's size in bytes."""
    meta = {
        "config": to_dict(config),
        "obs_size": int(obs_size),
        "action_size": int(action_size),
        "env_steps": int(np.asarray(ts.env_steps).reshape(-1)[0]),
        "iteration": int(np.asarray(ts.iteration).reshape(-1)[0]),
        **(extra or {}),
    }
    body = serialization.msgpack_serialize({
        "meta": json.dumps(meta),
        "state": serialization.to_state_dict(jax.device_get(ts)),
        "trees": {name: {str(i): np.asarray(x) for i, x in enumerate(jax.tree.leaves(jax.device_get(t)))}
                  for name, t in (trees or {}).items()},
    })
    data = serialization.msgpack_serialize({"format": CHECKPOINT_FORMAT, "sha256": hashlib.sha256(body).hexdigest(), "body": body})
    del body
    atomic_write_bytes(path, data, keep_previous=previous_checkpoint(path))
    return len(data)


def checkpoint_bytes(state_bytes: int, tree_bytes: int) -> int:
    """About the size of a checkpoint holding ``state_bytes`` of training state and ``tree_bytes``
    of further trees (the replay buffer): the arrays, their msgpack framing, the metadata."""
    return int(1.01 * (state_bytes + tree_bytes)) + (1 << 20)


def read_checkpoint_meta(path, obs_size: int | None = None, action_size: int | None = None) -> dict:
    """The metadata dict of the checkpoint at ``path`` (config, sizes, counters, extras).

    With ``obs_size``/``action_size`` given, raises unless the checkpoint was made for them.
    """
    path = Path(path)
    content = read_checkpoint(path)
    try:
        meta = json.loads(content["meta"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"checkpoint {path} is corrupt (unreadable metadata)") from None
    _check_sizes(f"checkpoint {path}", meta, obs_size, action_size)
    return meta


def load_checkpoint(path, template, obs_size: int | None = None, action_size: int | None = None):
    """Restore ``(ts, meta)`` from ``path`` into the structure of ``template`` (a fresh ``init``).

    Checks obs/action sizes against the environment's, and every array's shape and dtype
    against ``template``'s (a checkpoint of a different network raises, not a silent mess).
    The restored arrays are placed like ``template``'s (replicated over the trainer's devices),
    so they hit the same compiled training call.
    """
    path = Path(path)
    meta = read_checkpoint_meta(path, obs_size, action_size)
    state = read_checkpoint(path)["state"]
    try:
        restored = serialization.from_state_dict(template, state)
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint {path} does not match this configuration ({e})") from None
    want = jax.tree_util.tree_flatten_with_path(template)[0]
    got = jax.tree.leaves(restored)
    for (key_path, w), g in zip(want, got):
        if np.shape(w) != np.shape(g) or np.asarray(w).dtype != np.asarray(g).dtype:
            name = jax.tree_util.keystr(key_path)
            raise CheckpointError(
                f"checkpoint {path} does not match this configuration: {name} is "
                f"{np.asarray(g).dtype}{list(np.shape(g))}, expected {np.asarray(w).dtype}{list(np.shape(w))}"
            )
    placement = [t.sharding if isinstance(t, jax.Array) else None for t in jax.tree.leaves(template)]
    leaves = [jax.device_put(x, p) for x, p in zip(got, placement)]
    return jax.tree.unflatten(jax.tree.structure(restored), leaves), meta


def load_trees(path, templates: dict) -> dict:
    """The pytrees ``save_checkpoint`` stored under ``trees``, restored into the structure, shapes,
    dtypes and placement of ``templates`` (name -> pytree); ``CheckpointError`` on any mismatch."""
    path = Path(path)
    stored = read_checkpoint(path).get("trees") or {}
    out = {}
    for name, template in templates.items():
        leaves, treedef = jax.tree.flatten(template)
        got = stored.get(name)
        if not isinstance(got, dict) or len(got) != len(leaves):
            raise CheckpointError(f"checkpoint {path} holds no {name.replace('_', ' ')} of this run (written by another version?)")
        restored = []
        for i, want in enumerate(leaves):
            x = got.get(str(i))
            if not isinstance(x, np.ndarray) or x.shape != np.shape(want) or x.dtype != np.asarray(want).dtype:
                raise CheckpointError(f"checkpoint {path} does not match this configuration: {name} leaf {i} is "
                                      f"{getattr(x, 'dtype', type(x).__name__)}{list(np.shape(x))}, expected "
                                      f"{np.asarray(want).dtype}{list(np.shape(want))}")
            restored.append(jax.device_put(x, want.sharding) if isinstance(want, jax.Array) else x)
        out[name] = jax.tree.unflatten(treedef, restored)
    return out


# --- the exported policy ---------------------------------------------------------------------


def _policy_paths(path) -> tuple[Path, Path]:
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".msgpack", ".json") else path
    return stem.with_name(stem.name + ".msgpack"), stem.with_name(stem.name + ".json")


FORWARD_PASS = (
    "a = tanh(m), m = the first action_size outputs of the head: x0 = (obs - obs_mean) / obs_std; "
    "x_{i+1} = relu(x_i @ actor.params.hidden_i.kernel + hidden_i.bias) for each hidden layer; "
    "out = x_L @ head.kernel + head.bias, of size 2 * action_size = [mean (action_size), log_std (action_size)]; "
    "log_std is only used in training. float32; kernels are (inputs, outputs). "
    "Reference: xuav_jax.flight.policy.numpy_forward (plain numpy), xuav_jax.sac.policy_apply (jax)."
)


def input_text(layout: FeatureLayout) -> str:
    """What a card says its inputs are."""
    return (f"the {layout.num_features} features of xuav_jax.sim.features.FeatureLayout({layout.rows}, {layout.cols}).names "
            f"(the {layout.rows} x {layout.cols} depth grid row-major, then 2D Distance, Relative Yaw, Velocity, Yaw Rate), "
            "in that order, unnormalised")


def _mapping(value) -> dict:
    return value if isinstance(value, dict) else {}


def policy_contract(card: dict) -> Contract:
    """The :class:`~xuav_jax.sim.features.Contract` a policy card records: each field from its
    ``contract``, else (a card written before contracts) the card's ``grid_rows`` / ``grid_cols``
    and its config tree's env, else the default (``EnvConfig()``'s: the paper's 5 x 5 grid, 20 m,
    110 x 70 degrees, 0.2 m, 120 m); ``CheckpointError`` for a value that is no setting."""
    env = _mapping(_mapping(card.get("config")).get("env"))
    recorded = [_mapping(card.get("contract")), {k: card[k] for k in ("grid_rows", "grid_cols") if k in card},
                {**_mapping(env.get("camera")), **({"goal_distance": env["goal_distance"]} if "goal_distance" in env else {})}]
    values = {f.name: next((source[f.name] for source in recorded if f.name in source), getattr(Contract(), f.name))
              for f in dataclasses.fields(Contract)}
    rows, cols = values["grid_rows"], values["grid_cols"]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in (rows, cols)):
        raise CheckpointError(f"a policy card records a depth grid of {rows!r} x {cols!r}, not two whole numbers >= 1")
    for name, value in values.items():
        if name not in ("grid_rows", "grid_cols"):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise CheckpointError(f"a policy card records {Contract.PATHS[name]} {value!r}, not a number")
            values[name] = float(value)
    return Contract(**values)


def check_contract(source: str, card: dict, contract: Contract) -> None:
    """:class:`ContractMismatchError` unless the card's contract is ``contract`` (the env's):
    :class:`GridMismatchError` for another grid, else one line naming every other setting that differs."""
    have = policy_contract(card)
    if have.layout != contract.layout:
        raise GridMismatchError(
            f"{source} was trained on a {have.grid_rows}x{have.grid_cols} depth grid but the environment has "
            f"{contract.grid_rows}x{contract.grid_cols}: pass --set env.camera.grid_rows={have.grid_rows} "
            f"env.camera.grid_cols={have.grid_cols}, or a policy trained on {contract.grid_rows}x{contract.grid_cols}")
    wrong = have.differences(contract)
    if wrong:
        paths = [Contract.PATHS[name] for name in wrong]
        raise ContractMismatchError(
            f"{source} was trained with " + ", ".join(f"{path} {getattr(have, n)}" for path, n in zip(paths, wrong))
            + " but the environment has " + ", ".join(f"{getattr(contract, n)}" for n in wrong)
            + ": its features would mean something else; pass --set "
            + " ".join(f"{path}={getattr(have, n)}" for path, n in zip(paths, wrong)) + ", or a policy trained for this env")


def export_policy(path, policy_params: dict, config, obs_size: int, action_size: int, card: dict | None = None,
                  within=None):
    """Write ``<path>.msgpack`` (params for ``policy_apply``) and the JSON card ``<path>.json``.

    ``policy_params`` is ``Trainer.policy_params(ts)``; ``config`` the run's config tree (its env's
    :class:`~xuav_jax.sim.features.Contract` is recorded as ``contract``, the grid also as
    ``grid_rows``, ``grid_cols``).
    ``card`` adds fields to the card (env name, env steps, success rate, ...); ``within``: the
    folder (a run folder) below which no name may be a symbolic link (``files.atomic_write_bytes``).
    Returns the two paths.
    """
    msgpack_path, card_path = _policy_paths(path)
    contract = getattr(getattr(config, "env", None), "contract", None)
    layout = contract.layout if contract is not None else None
    if layout is not None and layout.num_features != int(obs_size):
        layout = None  # not the navigation env's observation (the toy env's): no contract to record
    grid = {} if layout is None else {"grid_rows": layout.rows, "grid_cols": layout.cols,
                                      "contract": dataclasses.asdict(contract)}
    params = jax.device_get(policy_params)
    content = {
        "format": POLICY_FORMAT,
        "obs_size": int(obs_size),
        "action_size": int(action_size),
        "params": serialization.to_state_dict(params),
    }
    full_card = {
        "format": POLICY_FORMAT,
        "obs_size": int(obs_size),
        "action_size": int(action_size),
        **grid,
        "actor_hidden": list(actor_from_params(params["actor"]).hidden),
        "activation": "relu",
        "forward_pass": FORWARD_PASS,
        "inputs": "the env's observation, in order, unnormalised" if layout is None else input_text(layout),
        "outputs": "[velocity action, yaw-rate action] in [-1, 1]: v = (a0 + 1) / 2 * 8 m/s, omega = a1 * 80 deg/s (positive = right)",
        "weights": msgpack_path.name,
        "config": to_dict(config),
        **(card or {}),
    }
    atomic_write_bytes(msgpack_path, serialization.msgpack_serialize(content), within=within)
    atomic_write_bytes(card_path, (json.dumps(full_card, indent=2) + "\n").encode(), within=within)
    return msgpack_path, card_path


def load_policy_params(path, obs_size: int | None = None, action_size: int | None = None,
                       contract: Contract | None = None) -> tuple[dict, dict]:
    """``(params, card)`` of an exported policy; ``policy_apply(params, obs)`` runs it.

    ``contract`` (the env's, ``EnvConfig.contract``) checks the card's first
    (:func:`check_contract`) and sets ``obs_size`` to its feature count."""
    msgpack_path, card_path = _policy_paths(path)
    if not card_path.is_file():
        raise CheckpointError(f"policy card {card_path} does not exist (export_policy writes it beside {msgpack_path.name})")
    try:
        card = json.loads(card_path.read_text())
    except (OSError, ValueError):
        raise CheckpointError(f"policy card {card_path} is not valid JSON") from None
    content = _read_msgpack(msgpack_path, "policy")
    if content.get("format") != POLICY_FORMAT or not isinstance(card, dict) or card.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"policy {msgpack_path} is not a {POLICY_FORMAT} file")
    for name in ("obs_size", "action_size"):
        if content.get(name) != card.get(name):
            raise CheckpointError(f"policy {msgpack_path} and its card disagree on {name}")
    if contract is not None:
        check_contract(f"policy {msgpack_path}", card, contract)
        obs_size = contract.layout.num_features
    _check_sizes(f"policy {msgpack_path}", card, obs_size, action_size)
    params = content.get("params")
    try:
        head = params["actor"]["params"]["head"]["kernel"]
        shapes_ok = (
            params["obs_mean"].shape == (card["obs_size"],)
            and params["obs_std"].shape == (card["obs_size"],)
            and head.shape[-1] == 2 * card["action_size"]
            and params["actor"]["params"]["hidden_0"]["kernel"].shape[0] == card["obs_size"]
        )
    except (KeyError, TypeError, AttributeError):
        shapes_ok = False
    if not shapes_ok:
        raise CheckpointError(f"policy {msgpack_path} is corrupt (its parameters do not match obs/action sizes)")
    check_policy_params(params, f"policy {msgpack_path}")
    return jax.device_put(params), card


def check_policy_params(params: dict, source: str) -> None:
    """``CheckpointError`` unless every number of the exported policy ``params`` is finite, its
    weights, biases and normaliser mean within :data:`MAX_WEIGHT`, its normaliser scales within
    :data:`OBS_STD_RANGE`: the one check every policy load makes (eval, explain, report, deploy,
    export, ship).  Bounded, finite weights give finite pre-activations for every finite input,
    and tanh bounds the action."""
    named = jax.tree_util.tree_flatten_with_path(params)[0]
    for key_path, leaf in named:
        a = np.asarray(leaf)
        name = jax.tree_util.keystr(key_path)
        if not np.issubdtype(a.dtype, np.number):
            raise CheckpointError(f"{source} is corrupt: {name} is {a.dtype}, not numbers")
        if not np.isfinite(a).all():
            raise CheckpointError(f"{source} has non-finite weights ({name}): it is not a trained policy")
    std = np.asarray(params["obs_std"], np.float64)
    if not (std.min() >= OBS_STD_RANGE[0] and std.max() <= OBS_STD_RANGE[1]):
        raise CheckpointError(f"{source} has normaliser scales {std.min():.3g} .. {std.max():.3g}, outside "
                              f"[{OBS_STD_RANGE[0]:g}, {OBS_STD_RANGE[1]:g}]: it is not a trained policy")
    for key_path, leaf in named:
        name = jax.tree_util.keystr(key_path)
        if "obs_std" in name:
            continue
        largest = float(np.abs(np.asarray(leaf, np.float64)).max(initial=0.0))
        if largest > MAX_WEIGHT:
            raise CheckpointError(f"{source} has a weight of magnitude {largest:.3g} in {name}, above the {MAX_WEIGHT:g} no "
                                  "trained policy reaches: it has diverged or is not a policy")


def load_policy(path, obs_size: int | None = None, action_size: int | None = None, contract: Contract | None = None):
    """``(policy_fn, card)``: ``policy_fn(obs) -> action`` with the params bound.

    ``policy_fn`` is pure, jittable and differentiable w.r.t. ``obs`` ``(..., obs_size)``.
    Pass ``obs_size``/``action_size`` (or the env's ``contract``) to have them validated against the file.
    """
    params, card = load_policy_params(path, obs_size, action_size, contract)

    def policy_fn(obs):
        return policy_apply(params, obs)

    return policy_fn, card
