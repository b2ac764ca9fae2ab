"""Losses as pure functions. Networks enter as functions so each loss can be checked by hand.

q_fn(q_params, obs [B, o], act [B, a]) -> [2, B]   (twin critics)
v_fn(v_params, obs [B, o]) -> [B]
sample_fn(policy_params, obs, key) -> (action [B, a], log_prob [B])
det_fn(policy_params, obs) -> action [B, a]         (TD3's deterministic actor)

SAC v2 form ("q" critic, the public SAC-NF code's):
    y = s_r r + gamma (1 - terminal) (min_i Q'_i(s', a') - alpha log pi(a'|s')),   a' ~ pi(.|s')
    L_Q = sum_i 1/2 mean (Q_i(s, a) - y)^2
SAC v1 form ("v" critic, Algorithm 1 of the paper):
    L_V = 1/2 mean (V(s) - [min_i Q_i(s, a~) - alpha log pi(a~|s)])^2,   a~ ~ pi(.|s)
    L_Q = sum_i 1/2 mean (Q_i(s, a) - (s_r r + gamma (1 - terminal) V'(s')))^2
Policy: L_pi = mean (alpha log pi(a~|s) - min_i Q_i(s, a~)); temperature: -log_alpha (log pi + H_target).
`terminal` is 1 only at true terminations: time-limit ends bootstrap.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

sg = jax.lax.stop_gradient


def soft_q_target(reward, terminal, next_value, gamma, reward_scale):
    return reward_scale * reward + gamma * (1.0 - terminal) * next_value


def critic_loss_q(q_params, target_q_params, batch, next_action, next_log_prob, alpha, gamma, reward_scale, q_fn):
    """Twin-Q loss with target Q networks (SAC v2)."""
    next_q = jnp.min(q_fn(target_q_params, batch.next_obs, next_action), axis=0)
    y = sg(soft_q_target(batch.reward, batch.terminal, next_q - alpha * next_log_prob, gamma, reward_scale))
    q = q_fn(q_params, batch.obs, batch.action)
    return jnp.sum(0.5 * jnp.mean((q - y) ** 2, axis=-1))


def critic_loss_v(q_params, target_v_params, batch, gamma, reward_scale, q_fn, v_fn):
    """Twin-Q loss bootstrapped from the target V network (SAC v1, Algorithm 1)."""
    y = sg(soft_q_target(batch.reward, batch.terminal, v_fn(target_v_params, batch.next_obs), gamma, reward_scale))
    q = q_fn(q_params, batch.obs, batch.action)
    return jnp.sum(0.5 * jnp.mean((q - y) ** 2, axis=-1))


def value_loss(v_params, obs, v_target, v_fn):
    """L_V with v_target = min Q(s, a~) - alpha log pi(a~|s) (held fixed)."""
    return 0.5 * jnp.mean((v_fn(v_params, obs) - sg(v_target)) ** 2)


def actor_loss(policy_params, q_params, obs, key, alpha, sample_fn, q_fn):
    """L_pi; aux = (log_prob, min Q) of the fresh actions, reused by the V and alpha losses."""
    action, log_prob = sample_fn(policy_params, obs, key)
    q = jnp.min(q_fn(sg(q_params), obs, action), axis=0)
    return jnp.mean(alpha * log_prob - q), (log_prob, q)


def alpha_loss(log_alpha, log_prob, target_entropy):
    return -jnp.mean(log_alpha * sg(log_prob + target_entropy))


def td3_critic_loss(q_params, target_q_params, target_policy_params, batch, key, gamma, reward_scale,
                    target_noise, noise_clip, det_fn, q_fn):
    """TD3: clipped double-Q target with target policy smoothing."""
    a = det_fn(target_policy_params, batch.next_obs)
    noise = jnp.clip(target_noise * jax.random.normal(key, a.shape), -noise_clip, noise_clip)
    next_action = jnp.clip(a + noise, -1.0, 1.0)
    next_q = jnp.min(q_fn(target_q_params, batch.next_obs, next_action), axis=0)
    y = sg(soft_q_target(batch.reward, batch.terminal, next_q, gamma, reward_scale))
    q = q_fn(q_params, batch.obs, batch.action)
    return jnp.sum(0.5 * jnp.mean((q - y) ** 2, axis=-1))


def td3_actor_loss(policy_params, q_params, obs, det_fn, q_fn):
    """TD3's deterministic policy gradient through the first critic."""
    return -jnp.mean(q_fn(sg(q_params), obs, det_fn(policy_params, obs))[0])


def polyak(target, online, tau, one_minus_tau=None):
    """(1 - tau) target + tau online; `one_minus_tau` given: that value for 1 - tau (a traced tau
    comes with 1 - tau rounded once from float64, as a Python constant tau gives)."""
    keep = 1.0 - tau if one_minus_tau is None else one_minus_tau
    return jax.tree_util.tree_map(lambda t, o: keep * t + tau * o, target, online)
