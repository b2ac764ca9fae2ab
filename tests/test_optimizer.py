"""The optimizer: each group's Adam on one flat vector gives the same updates as leaf by leaf."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nfsac_jax import replay as replay_lib
from nfsac_jax.bench.update import _Shape
from nfsac_jax.config import resolve
from nfsac_jax.trainer import Program, make_optimizer


@pytest.mark.parametrize("overrides", [
    dict(policy="gaussian", flows=0, autotune=True),
    dict(policy="radial", flows=3, flow_weight_decay=1e-3, lr_phi=1e-3),
    dict(policy="planar", flows=2, critic="v"),
    dict(algo="td3", policy="gaussian", flows=0, alpha=0.0),
])
def test_flat_adam_equals_per_leaf_adam(overrides):
    cfg = resolve(None, env="four_goals", hidden=(32,), critic_hidden=(32, 32), batch_size=64,
                  buffer_size=1024, **overrides)
    p = Program(cfg, env=_Shape(5, 2))
    key = jax.random.PRNGKey(3)
    params = {"policy": p.policy.init(key, 5), "q": p.critics.init_q(key, 5, 2), "log_alpha": jnp.zeros(())}
    target = {"q": params["q"]}
    if cfg.critic == "v":
        params["v"] = p.critics.init_v(key, 5)
        target = {"v": params["v"]}
    if cfg.algo == "td3":
        target["policy"] = params["policy"]
    ks = jax.random.split(key, 4)
    rows = replay_lib.Transition(jax.random.normal(ks[0], (1024, 5)), jax.random.uniform(ks[1], (1024, 2), minval=-1),
                                 jax.random.normal(ks[2], (1024,)), jax.random.normal(ks[3], (1024, 5)),
                                 jnp.zeros((1024,)))
    buf = replay_lib.insert(replay_lib.init(1024, 5, 2), rows)

    def run(tx):
        p.tx = tx  # read when update is traced: one jit per optimizer
        update = jax.jit(p.update)
        state = (params, target, tx.init(params))
        for n in range(4):
            k = jax.random.fold_in(key, n)
            out = update(*state, jnp.asarray(n), replay_lib.sample(buf, k, 64), k)
            state = out[:3]
        return state

    flat = run(make_optimizer(dataclasses.replace(cfg, optimizer_layout="flat")))
    per_leaf = run(make_optimizer(dataclasses.replace(cfg, optimizer_layout="per_leaf")))
    moved = jax.tree_util.tree_map(lambda a, b: float(jnp.max(jnp.abs(a - b))), flat[0], params)
    assert max(jax.tree_util.tree_leaves(moved)) > 1e-4  # the updates did change the parameters
    for a, b in zip(jax.tree_util.tree_leaves(flat[:2]), jax.tree_util.tree_leaves(per_leaf[:2])):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    # the flat optimizer keeps one moment vector per group, not one per leaf
    assert len(jax.tree_util.tree_leaves(flat[2])) < len(jax.tree_util.tree_leaves(per_leaf[2]))


def test_optimizer_layout_field_and_flag(tmp_path, capsys):
    from nfsac_jax.cli import main

    def moments(layout):
        state = Program(resolve(None, env="four_goals", optimizer_layout=layout)).init(jax.random.PRNGKey(0))
        return len(jax.tree_util.tree_leaves(state.opt_state))

    assert moments("flat") < moments("per_leaf")
    out = tmp_path / "run"
    assert main(["train", "--env", "four_goals", "--optimizer-layout", "diagonal", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "optimizer_layout" in err and "per_leaf, flat" in err and not out.exists()
