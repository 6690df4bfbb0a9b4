"""The deterministic policy as an ONNX graph, built from the policy file's weights.

``python -m xuav_jax.release export --onnx policy.onnx [--policy PATH]`` writes it (default:
the shipped policy, :func:`xuav_jax.flight.policy.default_policy`); any ONNX runtime then flies
the policy without Python or JAX.

The graph is :func:`xuav_jax.flight.policy.numpy_forward`, node for node::

    obs (N, F) float32 -> Sub(obs_mean) -> Div(obs_std)
        -> [MatMul(hidden_i.kernel) -> Add(hidden_i.bias) -> Relu] for each hidden layer
        -> MatMul(head.kernel[:, :2]) -> Add(head.bias[:2]) -> Tanh -> Clip(-1, 1) -> action (N, 2) float32

(``Clip`` keeps the output in the action space ``Box(-1, 1)``: a runtime's float32 tanh may
round past 1, by 1e-7.)

Only the head's mean half is exported; its log-std half serves training's exploration alone.

Why the ``onnx`` helper API on the card's weights, not jax2onnx: the policy is a fixed MLP
whose forward pass the card already spells out (``forward_pass``), so the graph is a dozen
nodes written once from the weights, one-to-one with the numpy reference a flight computer
copies; it needs no tracer of JAX programs (one dependency fewer beside the pinned jax, and
nothing a tracer's version could change in the graph), and it reads the exported policy file,
not the training code's flax module.  Opset 17 and IR version 8 (ONNX 1.12's) keep the file
loadable by runtimes older than the pinned one, as flight computers tend to carry.

Inputs: ``obs`` (N, F) float32, the raw (unnormalised) features of the depth grid the policy's
card records (``F = 29`` for the default 5 x 5; :class:`xuav_jax.sim.features.FeatureLayout`)
in that order (see :func:`input_doc`); the
policy's normaliser is inside the graph.  Outputs: ``action`` (N, 2) float32 in [-1, 1]
(see :data:`OUTPUT_DOC`).  The file's metadata (``metadata_props``) repeats both, names the
features in order and records the source policy's SHA-256 and env steps.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from xuav_jax.errors import UserError
from xuav_jax.sim import features

OPSET = 17
IR_VERSION = 8
INPUT_NAME, OUTPUT_NAME = "obs", "action"

def input_doc(layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> str:
    """What the graph's input is, for a policy of ``layout``'s depth grid and range."""
    r = layout.depth_range
    return (
        f"obs (N, {layout.num_features}) float32, raw features in this order: "
        f"{layout.depth_names[0]} .. {layout.depth_names[-1]} (the {layout.rows} x {layout.cols} depth grid, row-major, "
        f"row 1 = top of the image, column 1 = left): ({r:g} m - closest planar depth in the cell) / {r:g} m, "
        f"0 when nothing lies within {r:g} m; 2D Distance: distance to the goal in metres / 120 m; "
        f"Relative Yaw: angle to turn right to face the goal in radians / pi, in [-1, 1]; "
        f"Velocity: planar speed in m/s / 8 m/s; Yaw Rate: yaw rate in rad/s / (80 deg/s in rad/s), "
        f"positive = turning right (clockwise seen from above). Not normalised: the graph normalises."
    )


INPUT_DOC = input_doc()
"""the input of a policy of the default 5 x 5 grid"""
OUTPUT_DOC = (
    f"action (N, {features.NUM_ACTIONS}) float32 in [-1, 1], the deterministic action tanh(mean): "
    f"[velocity, yaw rate]; velocity command = (action[0] + 1) / 2 * 8 m/s along the heading, "
    f"yaw-rate command = action[1] * 80 deg/s, positive = turn right (clockwise seen from above)."
)


def build_model(params: dict, card: dict | None = None, source: str = "", sha256: str = ""):
    """The ``onnx.ModelProto`` of exported policy ``params`` (what ``load_policy_params`` returns,
    as numpy); ``card`` (its depth grid names the inputs), ``source`` and ``sha256`` describe it in
    the metadata."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    from xuav_jax.sac.checkpoint import policy_contract

    layout = policy_contract(card or {}).layout
    in_doc = input_doc(layout)

    layers = params["actor"]["params"]
    depth = sum(1 for name in layers if name.startswith("hidden_"))
    f32 = lambda a: np.ascontiguousarray(np.asarray(a, np.float32))  # noqa: E731
    head_kernel, head_bias = f32(layers["head"]["kernel"]), f32(layers["head"]["bias"])
    actions = head_kernel.shape[1] // 2
    weights = {"obs_mean": f32(params["obs_mean"]), "obs_std": f32(params["obs_std"])}
    nodes = [helper.make_node("Sub", [INPUT_NAME, "obs_mean"], ["centred"]),
             helper.make_node("Div", ["centred", "obs_std"], ["x0"])]
    x = "x0"
    for i in range(depth):
        weights[f"hidden_{i}.kernel"] = f32(layers[f"hidden_{i}"]["kernel"])
        weights[f"hidden_{i}.bias"] = f32(layers[f"hidden_{i}"]["bias"])
        nodes += [helper.make_node("MatMul", [x, f"hidden_{i}.kernel"], [f"h{i}_matmul"]),
                  helper.make_node("Add", [f"h{i}_matmul", f"hidden_{i}.bias"], [f"h{i}_pre"]),
                  helper.make_node("Relu", [f"h{i}_pre"], [f"x{i + 1}"])]
        x = f"x{i + 1}"
    weights["head.kernel[:, :A]"] = f32(head_kernel[:, :actions])
    weights["head.bias[:A]"] = f32(head_bias[:actions])
    nodes += [helper.make_node("MatMul", [x, "head.kernel[:, :A]"], ["mean_matmul"]),
              helper.make_node("Add", ["mean_matmul", "head.bias[:A]"], ["mean"]),
              helper.make_node("Tanh", ["mean"], ["squashed"]),
              helper.make_node("Clip", ["squashed", "action_low", "action_high"], [OUTPUT_NAME])]
    weights["action_low"], weights["action_high"] = np.asarray(-1.0, np.float32), np.asarray(1.0, np.float32)
    obs_size = weights["obs_mean"].shape[0]
    graph = helper.make_graph(
        nodes, "xuav_jax_policy",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", obs_size], in_doc)],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", actions], OUTPUT_DOC)],
        initializer=[numpy_helper.from_array(a, name) for name, a in weights.items()],
        doc_string=f"xuav_jax deterministic UAV navigation policy: raw {obs_size} features in, [velocity, yaw rate] commands out",
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="xuav_jax",
                              ir_version=IR_VERSION, doc_string=f"{in_doc}\n{OUTPUT_DOC}")
    meta = {
        "inputs": in_doc,
        "outputs": OUTPUT_DOC,
        "feature_names": json.dumps(list(layout.names)),
        "action_names": json.dumps(list(features.ACTION_NAMES)),
        "source_policy": source,
        "source_policy_sha256": sha256,
        "source_env_steps": str(card.get("env_steps", "")),
        "forward_pass": card.get("forward_pass", ""),
        "reference": "xuav_jax.flight.policy.numpy_forward",
    }
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return model


class OnnxExportError(UserError):
    """A policy that cannot be exported, or no onnx package to export it with (one line)."""


def export(policy: str | Path | None, out: str | Path) -> dict:
    """Write the ONNX graph of ``policy`` (a ``.msgpack`` with its card; default the shipped
    one) to ``out`` atomically (whole or not at all); returns what was written.
    :class:`OnnxExportError` or ``CheckpointError`` for a policy that cannot be used; the
    command (``release export``) checks ``out`` can be written before it calls this."""
    import jax

    from xuav_jax.files import atomic_write_bytes
    from xuav_jax.flight.policy import default_policy, digest
    from xuav_jax.sac.checkpoint import load_policy_params, policy_contract

    try:
        import onnx  # noqa: F401
    except ImportError:
        raise OnnxExportError('the ONNX export needs the onnx package: pip install "xuav_jax[interop]"') from None
    path = Path(policy) if policy else default_policy()
    if not path.is_file():
        raise OnnxExportError(f"policy {path} does not exist")
    params, card = load_policy_params(path, action_size=features.NUM_ACTIONS)
    grid = policy_contract(card).layout
    if card.get("obs_size") != grid.num_features:
        raise OnnxExportError(f"policy {path} has {card.get('obs_size')} inputs but its card's {grid} depth grid "
                              f"needs {grid.num_features}")
    model = build_model(jax.device_get(params), card, source=path.name, sha256=digest(path))
    data = model.SerializeToString()
    atomic_write_bytes(out, data)
    return {"onnx": str(out), "bytes": len(data), "policy": str(path), "policy_sha256": digest(path)}
