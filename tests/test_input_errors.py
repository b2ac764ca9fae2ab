"""Public functions refuse bad input with a one-line error naming the argument (issue #23, part 2).

Each case asserts the exception type and that the message starts with (or names) the argument.
CPU-cheap: no MJX environment is built; the load/act cases share one tiny four_goals run.
"""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import envs
import nfsac_jax
from nfsac_jax import analysis as A
from nfsac_jax import flows as F

KEY = jax.random.PRNGKey(0)
RNG = np.random.default_rng(23)
X1 = RNG.gamma(2.0, size=200)                   # a skewed 1-D sample
X2 = RNG.normal(size=(40, 2)).astype(np.float32)


def raises(exc, name, fn, *args, **kwargs):
    """fn(*args, **kwargs) raises `exc` with a one-line message that names `name`."""
    with pytest.raises(exc) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert type(info.value) is not IndexError and "\n" not in msg, msg
    assert msg.startswith(f"{name}:") or f"{name}:" in msg or f" {name} " in msg, msg
    return msg


# ------------------------------------------------------------------------------------------- analysis
def test_moments_of_1d_sample_are_one_dimension_like_scipy():
    sk, ku = A.skewness(X1), A.excess_kurtosis(X1)
    assert sk.shape == () and ku.shape == ()
    np.testing.assert_allclose(float(sk), stats.skew(X1), rtol=1e-4)
    np.testing.assert_allclose(float(ku), stats.kurtosis(X1, fisher=True), rtol=1e-4)
    np.testing.assert_allclose(float(A.skewness(X1, bias=False)), stats.skew(X1, bias=False), rtol=1e-4)
    np.testing.assert_allclose(float(A.excess_kurtosis(X1, bias=False)),
                               stats.kurtosis(X1, fisher=True, bias=False), rtol=1e-4)
    np.testing.assert_allclose(float(A.skewness(X1)), float(A.skewness(X1[:, None])[0]), rtol=1e-6)
    m = A.shape_moments(list(X1))                    # a list works too
    np.testing.assert_allclose(float(m["mean_excess_kurtosis"]), stats.kurtosis(X1), rtol=1e-4)
    # integers are converted to float32; results are float32
    ints = np.arange(12) ** 2
    assert A.skewness(ints).dtype == jnp.float32
    np.testing.assert_allclose(float(A.skewness(ints)), stats.skew(ints), rtol=1e-4)


def test_analysis_1d_elsewhere_and_checks_trace_under_jit_and_vmap():
    kl = A.kl_to_standard_normal(X1, np.zeros(200))
    np.testing.assert_allclose(float(kl), float(A.kl_to_standard_normal(X1[:, None], np.zeros(200))), rtol=1e-6)
    assert A.gap_statistic(X1[:50], ks=(1, 2), n_refs=2)["gap"].shape == (2,)
    assert A.kmeans_wk(X1[:50], 2, KEY).shape == ()
    # the checks only read static shapes and dtypes: jit and vmap still work
    np.testing.assert_allclose(jax.jit(A.skewness)(X2), A.skewness(X2), rtol=1e-6)
    batched = jax.vmap(A.kl_to_standard_normal)(jnp.stack([X2, X2]), jnp.zeros((2, 40)))
    assert batched.shape == (2,)


def _sample_fn(states, key, n):
    return jax.random.normal(key, (states.shape[0], n, 2)), jnp.zeros((states.shape[0], n))


REPORT = dict(n_gap_states=2, n_gap_actions=20, n_kl_states=2, n_kl_samples=20, ks=(1, 2), n_refs=2)

ANALYSIS_CASES = [
    ("x", A.skewness, (1.0,), {}),
    ("x", A.skewness, (np.zeros((0, 2)),), {}),
    ("x", A.skewness, (np.zeros((5, 0)),), {}),
    ("x", A.skewness, (np.ones((6, 2), bool),), {}),
    ("x", A.skewness, (np.ones((6, 2), complex),), {}),
    ("x", A.skewness, ("abc",), {}),
    ("x", A.skewness, ([[1.0, 2.0], [3.0]],), {}),
    ("bias", A.skewness, (X2,), {"bias": "no"}),
    ("x", A.skewness, (np.ones((2, 2)),), {"bias": False}),
    ("x", A.excess_kurtosis, (2.0,), {}),
    ("bias", A.excess_kurtosis, (X2,), {"bias": 0}),
    ("x", A.excess_kurtosis, (np.ones((3, 2)),), {"bias": False}),
    ("x", A.shape_moments, (np.zeros(0),), {}),
    ("x", A.kmeans_wk, (np.ones((2, 3, 2)), 2, KEY), {}),
    ("x", A.kmeans_wk, (np.ones((0, 2)), 1, KEY), {}),
    ("k", A.kmeans_wk, (X2, 0, KEY), {}),
    ("k", A.kmeans_wk, (X2[:3], 5, KEY), {}),
    ("k", A.kmeans_wk, (X2, 2.5, KEY), {}),
    ("k", A.kmeans_wk, (X2, 4, KEY), {"k_max": 3}),
    ("k_max", A.kmeans_wk, (X2, 2, KEY), {"k_max": 0}),
    ("key", A.kmeans_wk, (X2, 2, 3), {}),
    ("n_iter", A.kmeans_wk, (X2, 2, KEY), {"n_iter": -1}),
    ("n_restarts", A.kmeans_wk, (X2, 2, KEY), {"n_restarts": 0}),
    ("x", A.gap_statistic, (np.ones((0, 2)),), {"ks": (1,)}),
    ("x", A.gap_statistic, (np.ones((5, 2), bool),), {"ks": (1,)}),
    ("ks", A.gap_statistic, (X2,), {"ks": 3}),
    ("ks", A.gap_statistic, (X2,), {"ks": (2, 1)}),
    ("ks", A.gap_statistic, (X2,), {"ks": (1, 50)}),
    ("ks entries", A.gap_statistic, (X2,), {"ks": (1, "2")}),
    ("key", A.gap_statistic, (X2,), {"ks": (1, 2), "key": 5}),
    ("n_refs", A.gap_statistic, (X2,), {"ks": (1, 2), "n_refs": 0}),
    ("n_iter", A.gap_statistic, (X2,), {"ks": (1, 2), "n_iter": "a"}),
    ("reference", A.gap_statistic, (X2,), {"ks": (1, 2), "reference": "foo"}),
    ("batch_size", A.gap_statistic, (X2,), {"ks": (1, 2), "batch_size": 0}),
    ("result", A.gap_differences, ([1, 2],), {}),
    ("result", A.gap_differences, ({"k": [1, 2]},), {}),
    ("result['k']", A.gap_differences, ({"k": [2, 3], "gap": np.zeros(2)},), {}),
    ("result['gap']", A.gap_differences, ({"k": [1, 2], "gap": np.zeros(3)},), {}),
    ("samples", A.kl_to_standard_normal, (0.0, 0.0), {}),
    ("samples", A.kl_to_standard_normal, (np.zeros((0, 2)), np.zeros(0)), {}),
    ("samples", A.kl_to_standard_normal, (np.zeros((1, 2)), np.zeros(1)), {}),  # one sample: no variance
    ("samples", A.kl_to_standard_normal, (np.ones((5, 2), complex), np.zeros(5)), {}),
    ("log_probs", A.kl_to_standard_normal, (X1, 0.0), {}),
    ("log_probs", A.kl_to_standard_normal, (X2, np.zeros(39)), {}),
    ("log_probs", A.kl_to_standard_normal, (X2, "abc"), {}),
    ("eps", A.kl_to_standard_normal, (X2, np.zeros(40)), {"eps": -1.0}),
    ("log_probs", A.mean_kl_to_standard_normal, (X2, np.zeros((2, 40))), {}),
    ("params", A.count_params, ({"a": "abc"},), {}),
    ("config", A.policy_param_count, ("nope", 2, 2), {}),
    ("obs_size", A.policy_param_count, ({}, 0, 2), {}),
    ("act_size", A.policy_param_count, ({}, 2, "a"), {}),
    ("sample_fn", A.policy_shape_report, (3, np.zeros((3, 2)), KEY), REPORT),
    ("states", A.policy_shape_report, (_sample_fn, np.zeros((0, 2)), KEY), REPORT),
    ("states", A.policy_shape_report, (_sample_fn, 3.0, KEY), REPORT),
    ("states", A.policy_shape_report, (_sample_fn, {"a": np.zeros((3, 2)), "b": np.zeros((4, 2))}, KEY), REPORT),
    ("key", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), 0), REPORT),
    ("n_gap_actions", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "n_gap_actions": 0}),
    ("n_kl_states", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "n_kl_states": 1.5}),
    ("n_kl_samples", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "n_kl_samples": 1}),
    ("gap_chunk", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "gap_chunk": 0}),
    ("ks", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "ks": (1, 2, 30)}),
    ("reference", A.policy_shape_report, (_sample_fn, np.zeros((3, 2)), KEY), {**REPORT, "reference": "x"}),
    ("sample_fn", A.policy_shape_report,
     (lambda s, k, n: (jnp.zeros((s.shape[0], n)), jnp.zeros((s.shape[0], n))), np.zeros((3, 2)), KEY), REPORT),
]


@pytest.mark.parametrize("name, fn, args, kwargs", ANALYSIS_CASES,
                         ids=[f"{c[1].__name__}-{c[0]}-{i}" for i, c in enumerate(ANALYSIS_CASES)])
def test_analysis_refuses_bad_input(name, fn, args, kwargs):
    raises(ValueError, name, fn, *args, **kwargs)


# ---------------------------------------------------------------------------------------------- flows
PARAMS = {kind: F.init(kind, KEY, 3) for kind in F.KINDS}


def test_flows_accept_lists_and_ints_and_trace_under_jit_and_vmap():
    for kind, p in PARAMS.items():
        y, ld = F.make(kind, p).forward_and_log_det([0.1, 0.2, 0.3])
        assert y.dtype == jnp.float32 and ld.shape == ()
        y2, _ = F.make(kind, p).forward_and_log_det(np.array([0, 1, 2]))
        assert y2.dtype == jnp.float32
        as_lists = jax.tree_util.tree_map(lambda a: np.asarray(a).tolist(), p)
        np.testing.assert_allclose(getattr(F, kind).forward(as_lists, X2[:, :2].repeat(2, 1)[:, :3])[0],
                                   getattr(F, kind).forward(p, X2[:, :2].repeat(2, 1)[:, :3])[0], rtol=1e-6)
    kinds = ("radial", "planar", "iaf")
    cp = F.init_chain(kinds, KEY, 3)
    f = jax.jit(jax.vmap(lambda x: F.chain_forward(kinds, cp, x)))
    y, ld = f(jnp.ones((4, 3)))
    assert y.shape == (4, 3) and ld.shape == (4,)
    assert jax.jit(lambda x: F.tanh_forward(x)[1])(jnp.ones((2, 3))).shape == (2,)


FLOW_CASES = [
    ("radial x", lambda: F.make("radial", PARAMS["radial"]).forward(1.0)),
    ("radial x", lambda: F.make("radial", PARAMS["radial"]).forward(np.ones(3, bool))),
    ("planar x", lambda: F.make("planar", PARAMS["planar"]).forward(np.ones(3, complex))),
    ("iaf x", lambda: F.make("iaf", PARAMS["iaf"]).forward("abc")),
    ("radial y", lambda: F.make("radial", PARAMS["radial"]).inverse(np.ones((2, 4)))),
    ("radial x", lambda: F.radial.forward(PARAMS["radial"], np.ones(4))),
    ("planar x", lambda: F.planar.forward(PARAMS["planar"], np.ones((2, 4)))),
    ("planar y", lambda: F.planar.inverse(PARAMS["planar"], np.ones(2))),
    ("iaf y", lambda: F.iaf.inverse(PARAMS["iaf"], np.ones(2))),
    ("chain x", lambda: F.chain_forward(["radial"], [PARAMS["radial"]], np.ones(3, complex))),
    ("chain y", lambda: F.chain_inverse(["radial"], [PARAMS["radial"]], 2.0)),
    ("radial key", lambda: F.init("radial", 3, 3)),
    ("planar key", lambda: F.init("planar", jnp.zeros(3, jnp.uint32), 3)),
    ("iaf key", lambda: F.iaf.init(None, 3)),
    ("key", lambda: F.init_chain(["radial"], None, 2)),
    ("radial dtype", lambda: F.init("radial", KEY, 3, dtype=jnp.int32)),
    ("planar dtype", lambda: F.init("planar", KEY, 3, dtype="foo")),
    ("iaf scale", lambda: F.init("iaf", KEY, 3, scale="a")),
    ("iaf logit_bias", lambda: F.init("iaf", KEY, 3, logit_bias=None)),
    ("radial dim", lambda: F.init("radial", KEY, 3.0)),
    ("radial params['z0']", lambda: F.make("radial", {k: "a" for k in PARAMS["radial"]})),
    ("planar params['w']", lambda: F.make("planar", {**PARAMS["planar"], "w": np.array(["a", "b", "c"])})),
    ("iaf params['w0']", lambda: F.make("iaf", {**PARAMS["iaf"], "w0": np.ones((3, 12), bool)})),
    ("iaf context", lambda: F.iaf.forward(F.iaf.init(KEY, 3, cond_dim=2), np.ones(3), context=np.ones(2, complex))),
    ("kinds", lambda: F.iaf_orders("iaf")),
    ("kinds", lambda: F.iaf_orders(None)),
    ("scale, log_scale", lambda: F.affine_forward(np.ones(3), np.zeros(3))),
    ("affine mean, scale", lambda: F.affine_forward(np.ones(3), np.zeros(4), scale=np.ones(3))),
    ("affine mean, log_scale", lambda: F.affine_inverse(np.ones(3), np.zeros(3), log_scale=np.ones(2))),
    ("affine x", lambda: F.affine_forward(1.0, 0.0, scale=1.0)),
    ("affine y", lambda: F.affine_inverse("a", np.zeros(3), scale=np.ones(3))),
    ("affine mean, scale", lambda: F.DiagAffine(np.zeros(3), np.ones(3)).forward(np.ones(4))),
    ("tanh x", lambda: F.tanh_forward(1.0)),
    ("tanh x", lambda: F.tanh_forward("a")),
    ("tanh y", lambda: F.tanh_inverse(0.5)),
    ("eps", lambda: F.tanh_inverse(np.ones(2) * 0.5, eps="a")),
    ("eps", lambda: F.TanhSquash(eps=2.0)),
    ("tanh x", lambda: F.TanhSquash().forward(1.0)),
    ("x", lambda: F.tanh_log_det_elementwise("a")),
    ("planar steps", lambda: F.planar.inverse(PARAMS["planar"], np.ones(3), steps=0)),
]


@pytest.mark.parametrize("name, call", FLOW_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(FLOW_CASES)])
def test_flows_refuse_bad_input(name, call):
    raises(ValueError, name, call)


# ----------------------------------------------------------------------------------------------- envs
@pytest.mark.parametrize("name, args, kwargs", [
    ("name", ("nope",), {}),
    ("name", (None,), {}),
    ("name", (["four_goals"],), {}),
    ("episode_length", ("four_goals",), {"episode_length": 0}),
    ("episode_length", ("pitfall",), {"episode_length": "abc"}),
    ("episode_length", ("pitfall",), {"episode_length": "10"}),
    ("episode_length", ("four_goals",), {"episode_length": 10.5}),
    ("episode_length", ("four_goals",), {"episode_length": True}),
    ("foo", ("four_goals",), {"foo": 1}),
    ("foo", ("pitfall",), {"foo": 1}),
    ("max_step", ("four_goals",), {"max_step": "a"}),
    ("reward", ("four_goals",), {"reward": "x"}),
    ("include_time", ("four_goals",), {"include_time": "yes"}),
    ("start", ("pitfall",), {"start": (1.0,)}),
    ("pit_center", ("pitfall",), {"pit_center": None}),
    ("normalize_obs", ("pitfall",), {"normalize_obs": "yes"}),
])
def test_envs_make_refuses_bad_input(name, args, kwargs):
    raises(ValueError, name, envs.make, *args, **kwargs)


def test_envs_make_task_checks_and_good_input():
    raises(ValueError, "name", envs.make_task, "nope")
    raises(ValueError, "episode_length", envs.make_task, "four_goals", episode_length=0)
    raises(ValueError, "foo", envs.make_task, "pitfall", foo=1)
    env = envs.make("four_goals", episode_length=np.int64(5), goal_distance=2, bound=3)
    assert env.episode_length == 5 and envs.make("pitfall").episode_length == 50


# ------------------------------------------------------------------------------------ load / agent.act
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("errors") / "run")
    nfsac_jax.train("four_goals-sacnf", seeds=1, steps=100, eval_every=100, batch_size=16, buffer_size=100,
                    start_steps=50, hidden=(8,), critic_hidden=(8, 8), flows=1, eval_episodes=1, out=out)
    return out


def test_load_refuses_folders_that_are_not_runs(run_dir, tmp_path):
    raises(FileNotFoundError, "run_dir", nfsac_jax.load, str(tmp_path / "missing"))
    raises(FileNotFoundError, "run_dir", nfsac_jax.load, str(tmp_path))              # an empty folder
    (tmp_path / "file.txt").write_text("x")
    raises(FileNotFoundError, "run_dir", nfsac_jax.load, str(tmp_path / "file.txt"))
    raises(ValueError, "run_dir", nfsac_jax.load, None)
    raises(ValueError, "run_dir", nfsac_jax.load, 3)
    config = open(os.path.join(run_dir, "config.json")).read()
    policy = open(os.path.join(run_dir, "policy.msgpack"), "rb").read()

    def fake(name, cfg_text, policy_bytes):
        d = tmp_path / name
        d.mkdir()
        if cfg_text is not None:
            (d / "config.json").write_text(cfg_text)
        if policy_bytes is not None:
            (d / "policy.msgpack").write_bytes(policy_bytes)
        return str(d)

    raises(FileNotFoundError, "run_dir", nfsac_jax.load, fake("no_policy", config, None))
    raises(FileNotFoundError, "run_dir", nfsac_jax.load, fake("no_config", None, policy))
    raises(ValueError, "run_dir", nfsac_jax.load, fake("bad_json", "{not json", policy))
    raises(ValueError, "run_dir", nfsac_jax.load, fake("json_list", "[1, 2]", policy))
    raises(ValueError, "run_dir", nfsac_jax.load, fake("bad_field", json.dumps({"nope": 1}), policy))
    raises(ValueError, "run_dir", nfsac_jax.load, fake("bad_policy", config, b"garbage"))
    other = json.dumps(dict(json.loads(config), hidden=[4]))
    raises(ValueError, "run_dir", nfsac_jax.load, fake("other_run", other, policy))


@pytest.mark.parametrize("seed", [1, -1, "0", 0.0, None, True])
def test_load_refuses_bad_seeds(run_dir, seed):
    msg = raises(ValueError, "seed", nfsac_jax.load, run_dir, seed=seed)
    assert "[0, 0]" in msg


@pytest.fixture(scope="module")
def agent(run_dir):
    return nfsac_jax.load(run_dir, seed=np.int64(0))


def test_act_accepts_plain_input(agent):
    for obs in ([0.1, 0.2], np.zeros(2, np.int32), np.zeros((4, 2)), jnp.zeros((3, 2), jnp.float32)):
        a = agent.act(obs, KEY)
        assert a.dtype == jnp.float32 and a.shape == np.shape(obs)
    assert agent.act(np.zeros(2), jax.random.key(1)).shape == (2,)
    assert agent.act(np.zeros(2), deterministic=True).shape == (2,)


@pytest.mark.parametrize("name, args, kwargs", [
    ("obs", (np.zeros(3), KEY), {}),
    ("obs", (np.zeros((4, 5)), KEY), {}),
    ("obs", (0.0, KEY), {}),
    ("obs", (np.zeros(2, bool), KEY), {}),
    ("obs", (np.zeros(2, complex), KEY), {}),
    ("obs", ("ab", KEY), {}),
    ("key", (np.zeros(2), 3), {}),
    ("key", (np.zeros(2), jnp.zeros(3, jnp.uint32)), {}),
    ("key", (np.zeros((4, 2)), jax.random.split(KEY, 4)), {}),
    ("key", (np.zeros(2),), {}),
    ("deterministic", (np.zeros(2), KEY), {"deterministic": "no"}),
])
def test_act_refuses_bad_input(agent, name, args, kwargs):
    raises(ValueError, name, agent.act, *args, **kwargs)


def test_rollout_refuses_bad_input(agent):
    raises(ValueError, "n", agent.rollout, KEY, 0)
    raises(ValueError, "n", agent.rollout, KEY, "a")
    raises(ValueError, "key", agent.rollout, 3, 2)
    raises(ValueError, "deterministic", agent.rollout, KEY, 2, deterministic=None)
