"""The ONNX export (issue 26 item 4): ``python -m xuav_jax.release export --onnx`` writes the
deterministic policy; onnxruntime flies it as the numpy reference does, on observations
recorded by flying the shipped policy."""

import json
import subprocess
import sys

import jax
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from xuav_jax.release import __main__ as release  # noqa: E402
from xuav_jax.flight.policy import default_policy, digest, numpy_forward  # noqa: E402
from xuav_jax.sac.checkpoint import load_policy_params  # noqa: E402
from xuav_jax.sim import features  # noqa: E402

OBSERVATIONS = 10_000


@pytest.fixture(scope="module")
def flown(suburban_env):
    """The first 10,000 observations (and the actions taken) of 64 suburban episodes flown by
    the shipped policy, every step of each flight in turn (seed 0: the Table I row's episodes)."""
    from xuav_jax.flight.policy import load
    from xuav_jax.sim.rollout import run_episodes

    policy_fn, _ = load("sac")
    rec = run_episodes(suburban_env, jax.jit(policy_fn), 64, seed=0, record=True)
    steps = [(t, k) for k in range(64) for t in range(int(rec["length"][k]))]
    assert len(steps) >= OBSERVATIONS, f"64 flights gave {len(steps)} steps"
    t, k = np.array(steps[:OBSERVATIONS]).T
    return rec["obs"][t, k], rec["action"][t, k]


def _session(path):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _params(path):
    params, _ = load_policy_params(path, features.NUM_FEATURES, features.NUM_ACTIONS)
    return jax.device_get(params)


def test_onnxruntime_flies_as_numpy_forward_on_10000_recorded_observations(flown, tmp_path, capsys):
    obs, flown_actions = flown
    out = tmp_path / "policy.onnx"
    assert release.main(["export", "--onnx", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    actions = _session(out).run(["action"], {"obs": obs})[0]
    reference = numpy_forward(_params(default_policy()), obs)
    assert actions.shape == (OBSERVATIONS, features.NUM_ACTIONS) and actions.dtype == np.float32
    assert np.abs(actions - reference).max() <= 1e-5
    assert np.abs(actions).max() <= 1.0, "the graph clips to the action space Box(-1, 1)"
    assert [n.op_type for n in onnx.load(str(out)).graph.node][-2:] == ["Tanh", "Clip"]
    assert np.abs(actions - flown_actions).max() <= 1e-5, "the actions the policy flew (jax)"
    assert actions.std(axis=0).min() > 0.05, "the recorded observations should exercise both commands"
    one = _session(out).run(["action"], {"obs": obs[123:124]})[0]  # any batch size, one included
    np.testing.assert_allclose(one, reference[123:124], atol=1e-5)


def test_the_file_documents_its_inputs_outputs_and_source(tmp_path, capsys):
    out = tmp_path / "policy.onnx"
    assert release.main(["export", "--onnx", str(out)]) == 0
    capsys.readouterr()
    model = onnx.load(str(out))
    onnx.checker.check_model(model, full_check=True)
    (inp,), (outp,) = model.graph.input, model.graph.output
    dims = lambda v: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]  # noqa: E731
    assert (inp.name, dims(inp), outp.name, dims(outp)) == ("obs", ["N", 29], "action", ["N", 2])
    assert "20 m" in inp.doc_string and "8 m/s" in outp.doc_string and "80 deg/s" in outp.doc_string
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["feature_names"]) == list(features.FEATURE_NAMES)
    assert json.loads(meta["action_names"]) == list(features.ACTION_NAMES)
    assert meta["source_policy_sha256"] == digest(default_policy())
    assert "Relative Yaw" in meta["inputs"] and "positive = turn right" in meta["outputs"]
    assert [o.version for o in model.opset_import] == [17]


def test_policy_picks_the_weights(tmp_path, capsys):
    """``--policy PATH`` exports that policy: here the shipped one with its first layer halved."""
    from flax import serialization

    shipped = default_policy()
    content = serialization.msgpack_restore(shipped.read_bytes())
    layer = content["params"]["actor"]["params"]["hidden_0"]
    layer["kernel"] = np.asarray(layer["kernel"]) * 0.5
    other = tmp_path / "other.msgpack"
    other.write_bytes(serialization.msgpack_serialize(content))
    other.with_suffix(".json").write_bytes(shipped.with_suffix(".json").read_bytes())
    out = tmp_path / "other.onnx"
    assert release.main(["export", "--onnx", str(out), "--policy", str(other)]) == 0
    capsys.readouterr()
    obs = np.random.default_rng(0).uniform(0, 1, (500, features.NUM_FEATURES)).astype(np.float32)
    actions = _session(out).run(["action"], {"obs": obs})[0]
    np.testing.assert_allclose(actions, numpy_forward(_params(other), obs), atol=1e-5)
    assert np.abs(actions - numpy_forward(_params(shipped), obs)).max() > 1e-2
    assert {p.key: p.value for p in onnx.load(str(out)).metadata_props}["source_policy_sha256"] == digest(other)


@pytest.mark.slow
def test_the_package_imports_without_the_interop_packages():
    """``import xuav_jax`` (and the release command, and the interop package) load no gymnasium or onnx."""
    code = ("import sys, xuav_jax, xuav_jax.release.__main__, xuav_jax.interop; "
            "bad = {'gymnasium', 'onnx', 'onnxruntime'} & set(sys.modules); assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
