"""Ring-buffer semantics."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nfsac_jax import replay


def rows(start, n):
    v = jnp.arange(start, start + n, dtype=jnp.float32)
    return replay.Transition(v[:, None], v[:, None] * 2, v, v[:, None] + 0.5, jnp.zeros(n))


def test_insert_wraps_and_overwrites_oldest():
    r = replay.init(5, 1, 1)
    r = replay.insert(r, rows(0, 3))
    assert int(r.size) == 3 and int(r.ptr) == 3
    r = replay.insert(r, rows(3, 3))  # wraps: row 5 goes to slot 0
    assert int(r.size) == 5 and int(r.ptr) == 1
    np.testing.assert_array_equal(r.data.reward, [5, 1, 2, 3, 4])
    np.testing.assert_array_equal(r.data.next_obs[:, 0], np.array([5, 1, 2, 3, 4]) + 0.5)
    r = replay.insert(r, rows(6, 5))  # a full lap
    np.testing.assert_array_equal(r.data.reward, [10, 6, 7, 8, 9])
    assert int(r.ptr) == 1 and int(r.size) == 5


def test_insert_under_jit_keeps_fields_aligned():
    r = replay.init(7, 1, 1)
    ins = jax.jit(replay.insert)
    for i in range(6):
        r = ins(r, rows(3 * i, 3))
    # each row's fields come from the same transition
    np.testing.assert_array_equal(r.data.obs[:, 0], r.data.reward)
    np.testing.assert_array_equal(r.data.action[:, 0], 2 * r.data.reward)
    assert set(np.asarray(r.data.reward).tolist()) == set(range(11, 18))


def test_sample_only_valid_rows():
    r = replay.insert(replay.init(100, 1, 1), rows(1, 4))
    batch = replay.sample(r, jax.random.PRNGKey(0), 1000)
    vals = np.asarray(batch.reward)
    assert set(vals.tolist()) == {1.0, 2.0, 3.0, 4.0}  # never the zero rows past `size`
    counts = np.bincount(vals.astype(int), minlength=5)[1:]
    assert counts.min() > 180  # roughly uniform


def test_bad_sizes():
    with pytest.raises(ValueError, match="buffer_size"):
        replay.init(0, 1, 1)
    with pytest.raises(ValueError, match="larger than the buffer"):
        replay.insert(replay.init(2, 1, 1), rows(0, 3))
