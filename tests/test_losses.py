"""Losses against hand-computed small cases (networks replaced by tiny closed-form functions)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nfsac_jax import losses
from nfsac_jax.replay import Transition


def q_fn(p, obs, act):
    # Twin critics Q_i(s, a) = w_i * (sum s + sum a) + c_i   -> [2, B]
    x = obs.sum(-1) + act.sum(-1)
    return p["w"][:, None] * x[None, :] + p["c"][:, None]


def v_fn(p, obs):
    return p["w"] * obs.sum(-1) + p["c"]


BATCH = Transition(
    obs=jnp.array([[1.0, 0.0], [0.0, 2.0]]),
    action=jnp.array([[0.5], [-0.5]]),
    reward=jnp.array([1.0, -1.0]),
    next_obs=jnp.array([[2.0, 0.0], [1.0, 1.0]]),
    terminal=jnp.array([0.0, 1.0]),
)
QP = {"w": jnp.array([1.0, 2.0]), "c": jnp.array([0.0, 0.5])}
QT = {"w": jnp.array([0.5, 1.0]), "c": jnp.array([0.0, 0.0])}


def test_critic_loss_q_by_hand():
    next_action = jnp.array([[1.0], [0.0]])
    next_logp = jnp.array([-1.0, 2.0])
    alpha, gamma, scale = 0.1, 0.9, 2.0
    got = losses.critic_loss_q(QP, QT, BATCH, next_action, next_logp, alpha, gamma, scale, q_fn)
    # next x = [2+1, 2+0] = [3, 2]; target twins [0.5x, 1x] -> min = [1.5, 1.0]
    soft_next = np.array([1.5 - 0.1 * -1.0, 1.0 - 0.1 * 2.0])
    y = scale * np.array([1.0, -1.0]) + gamma * np.array([1.0, 0.0]) * soft_next
    x = np.array([1.5, 1.5])
    q = np.stack([1.0 * x + 0.0, 2.0 * x + 0.5])
    want = np.sum(0.5 * np.mean((q - y) ** 2, axis=-1))
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_critic_loss_v_by_hand_and_terminal_vs_truncation():
    vt = {"w": jnp.array(0.5), "c": jnp.array(1.0)}
    got = losses.critic_loss_v(QP, vt, BATCH, 0.9, 1.0, q_fn, v_fn)
    v_next = np.array([0.5 * 2 + 1, 0.5 * 2 + 1])
    y = np.array([1.0, -1.0]) + 0.9 * np.array([1.0, 0.0]) * v_next  # the terminal row does not bootstrap
    x = np.array([1.5, 1.5])
    q = np.stack([x, 2 * x + 0.5])
    np.testing.assert_allclose(got, np.sum(0.5 * np.mean((q - y) ** 2, -1)), rtol=1e-6)
    # A time-limit end is stored with terminal = 0, so it bootstraps exactly like a mid-episode step.
    truncated = BATCH.replace(terminal=jnp.zeros(2))
    y2 = np.array([1.0, -1.0]) + 0.9 * v_next
    got2 = losses.critic_loss_v(QP, vt, truncated, 0.9, 1.0, q_fn, v_fn)
    np.testing.assert_allclose(got2, np.sum(0.5 * np.mean((q - y2) ** 2, -1)), rtol=1e-6)


def test_value_actor_alpha_losses_by_hand():
    vp = {"w": jnp.array(2.0), "c": jnp.array(0.0)}
    v_target = jnp.array([1.0, 3.0])
    got = losses.value_loss(vp, BATCH.obs, v_target, v_fn)
    np.testing.assert_allclose(got, 0.5 * np.mean((np.array([2.0, 4.0]) - np.array([1.0, 3.0])) ** 2))

    def sample_fn(p, obs, key):
        return jnp.tile(p["a"], (obs.shape[0], 1)), jnp.array([-1.0, 0.5])

    pol = {"a": jnp.array([0.25])}
    loss, (logp, qmin) = losses.actor_loss(pol, QP, BATCH.obs, jax.random.PRNGKey(0), 0.2, sample_fn, q_fn)
    x = np.array([1.25, 2.25])
    qmin_want = np.minimum(x, 2 * x + 0.5)
    np.testing.assert_allclose(qmin, qmin_want)
    np.testing.assert_allclose(loss, np.mean(0.2 * np.array([-1.0, 0.5]) - qmin_want), rtol=1e-6)
    # dL/da = -dQmin/da = -1 per sample (Q1 is the min, slope 1 in a): mean over 2 samples of -1 each, 2 samples
    g = jax.grad(lambda p: losses.actor_loss(p, QP, BATCH.obs, None, 0.2, sample_fn, q_fn)[0])(pol)
    np.testing.assert_allclose(g["a"], [-1.0])
    # The actor's gradient never reaches the critic.
    gq = jax.grad(lambda q: losses.actor_loss(pol, q, BATCH.obs, None, 0.2, sample_fn, q_fn)[0])(QP)
    assert float(jnp.abs(gq["w"]).sum()) == 0.0

    la = jnp.log(0.5)
    got = losses.alpha_loss(la, jnp.array([-1.0, -3.0]), target_entropy=-1.0)
    np.testing.assert_allclose(got, -np.log(0.5) * np.mean([-2.0, -4.0]), rtol=1e-6)
    # entropy below target (log pi high) -> gradient pushes log_alpha up
    assert float(jax.grad(losses.alpha_loss)(la, jnp.array([2.0, 2.0]), -1.0)) < 0


def test_td3_losses_by_hand():
    def det_fn(p, obs):
        return jnp.tile(p["a"], (obs.shape[0], 1))

    pol = {"a": jnp.array([0.3])}
    # zero target noise: target = r + gamma (1 - d) min Q'(s', pi'(s'))
    got = losses.td3_critic_loss(QP, QT, pol, BATCH, jax.random.PRNGKey(1), 0.9, 1.0, 0.0, 0.5, det_fn, q_fn)
    xn = np.array([2.3, 2.3])
    y = np.array([1.0, -1.0]) + 0.9 * np.array([1.0, 0.0]) * np.minimum(0.5 * xn, xn)
    x = np.array([1.5, 1.5])
    q = np.stack([x, 2 * x + 0.5])
    np.testing.assert_allclose(got, np.sum(0.5 * np.mean((q - y) ** 2, -1)), rtol=1e-6)
    a_loss = losses.td3_actor_loss(pol, QP, BATCH.obs, det_fn, q_fn)
    np.testing.assert_allclose(a_loss, -np.mean(np.array([1.3, 2.3])), rtol=1e-6)


def test_polyak():
    out = losses.polyak({"w": jnp.array(0.0)}, {"w": jnp.array(1.0)}, 0.25)
    assert float(out["w"]) == pytest.approx(0.25)
