"""Memory of the compiled segment: the training state, held once, plus a small working set.

A GPU run once died of this: the in-training KL repeated every observation `analysis_samples`
times through the policy network, and XLA reserves a lax.cond branch's memory even when it is
not taken (7.2 GiB of temporaries for a 0.5 GiB hopper state). These tests read XLA's own
memory analysis of the compiled program, so they fail if that comes back.
"""
import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax.config import resolve
from nfsac_jax.policy import make_policy
from nfsac_jax.trainer import build, seed_keys


def _segment_memory(cfg):
    program = build(cfg)
    state = jax.eval_shape(jax.vmap(program.init), seed_keys(cfg))
    seg = jax.jit(jax.vmap(program.segment, in_axes=(0, None)), donate_argnums=0)
    return seg.lower(state, jnp.zeros((), bool)).compile().memory_analysis()


def _cfg(**kw):
    base = dict(seeds=2, buffer_size=200_000, batch_size=256, steps=2000, eval_every=1000,
                start_steps=100, eval_episodes=2, analysis_every=1000, analysis_states=1000)
    return resolve("four_goals-sacnf", **{**base, **kw})


def test_segment_temporaries_do_not_scale_with_analysis_samples():
    small = _segment_memory(_cfg(analysis_samples=50))
    large = _segment_memory(_cfg(analysis_samples=2000))
    # 1000 states x 2000 samples x 64 hidden units x 2 seeds would be ~1 GiB if the network ran
    # per sample; per state it is 50 states at a time.
    assert large.temp_size_in_bytes < 64 * 2**20, large.temp_size_in_bytes
    assert large.temp_size_in_bytes < 4 * small.temp_size_in_bytes + 8 * 2**20


def test_segment_updates_the_state_in_place():
    small, large = _segment_memory(_cfg(buffer_size=100_000)), _segment_memory(_cfg(buffer_size=800_000))
    for ma in (small, large):  # donated: the output state reuses the input buffers
        assert ma.alias_size_in_bytes >= 0.99 * ma.argument_size_in_bytes
    # no working copy of the replay: 8x the buffer adds (almost) nothing to the temporaries
    grown = large.argument_size_in_bytes - small.argument_size_in_bytes
    assert large.temp_size_in_bytes - small.temp_size_in_bytes < 0.05 * grown


def test_sample_n_equals_sampling_repeated_states():
    cfg = _cfg(flows=3)
    policy = make_policy(cfg, 2)
    params = policy.init(jax.random.PRNGKey(0), 2)
    obs = jax.random.normal(jax.random.PRNGKey(1), (7, 2))
    key = jax.random.PRNGKey(2)
    for squash in (True, False):
        a, lp = policy.sample_n(params, obs, key, 5, squash=squash)
        a2, lp2 = policy.sample_and_log_prob(params, jnp.repeat(obs[:, None], 5, axis=1), key, squash=squash)
        np.testing.assert_allclose(a, a2, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(lp, lp2, rtol=1e-5, atol=1e-5)
