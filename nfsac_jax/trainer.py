"""The training program: `make_train(config) -> train(key)`, pure, jit-able and vmap-able over seeds.

One iteration (read top to bottom in `Program.iteration`):
    1. act: a ~ pi(.|s) (uniform random for the first `start_steps` env steps) in `num_envs` envs
    2. step the auto-resetting environments, insert the transitions into the replay (O(num_envs))
    3. `updates_per_iter` gradient updates in a `lax.scan`: sample a batch, critic/value, actor
       (theta and phi), temperature, Polyak targets — one optax `multi_transform` step
One segment = `eval_every / num_envs` iterations in a `lax.scan`, then `eval_episodes`
deterministic episodes, all compiled. `train(key)` scans over all segments. The host runner
(runner.py) calls the same `segment` repeatedly instead, to log, checkpoint and resume.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

import envs
from nfsac_jax import analysis, losses
from nfsac_jax import replay as replay_lib
from nfsac_jax.config import Config, validate
from nfsac_jax.networks import Critics
from nfsac_jax.policy import make_policy
from nfsac_jax.shape import not_analysable

# Continuous hyperparameters that may be traced inputs of the compiled program (a sweep vmaps them
# like seeds; see HParams). Structural fields (policy, flows, sizes, num_envs, batch) stay static.
HPARAMS = ("alpha", "lr_q", "lr_v", "lr_theta", "lr_phi", "lr_alpha", "tau", "gamma", "reward_scale",
           "flow_weight_decay", "target_entropy")

# Quantities watched for NaN/inf, in the order of TrainState.nonfinite.
WATCHED = ("q_loss", "pi_loss", "v_loss", "alpha")
METRICS = ("q_loss", "pi_loss", "v_loss", "alpha", "entropy")


@struct.dataclass
class TrainState:
    params: dict          # {"policy": {"theta", "phi"}, "q", ["v"], "log_alpha"}
    target: dict          # {"q"} (q critic) | {"v"} (v critic) | {"q", "policy"} (td3)
    opt_state: Any
    env_state: Any        # leaves with a leading axis of num_envs
    replay: replay_lib.Replay
    key: jax.Array
    env_steps: jax.Array  # int32 [], environment steps taken (over all envs of this seed)
    updates: jax.Array    # int32 [], gradient updates applied
    ep_return: jax.Array  # [num_envs], return of each running training episode
    nonfinite: jax.Array  # int32 [len(WATCHED)]: env step where each went non-finite first, -1 never
    evals: Any = None     # EvalCohorts with eval_mode "overlap", else None


@struct.dataclass
class EvalCohorts:
    """Evaluations in flight (eval_mode "overlap"): C cohorts of E deterministic episodes, each of
    the policy as it was at the end of one segment. Cohort `slot` finishes at the end of the
    current segment (C segments cover an episode), is reported, and restarts with the new policy."""
    env_state: Any        # leaves [C, E, ...] (auto-resetting envs; `alive` masks after the end)
    policy: Any           # policy parameters, stacked [C, ...]
    ret: jax.Array        # [C, E] return so far
    alive: jax.Array      # [C, E] bool: the episode has not ended
    started: jax.Array    # [C] int32: env_steps of the evaluated policy; -1: empty slot
    slot: jax.Array       # int32 []


@struct.dataclass
class HParams:
    """The per-agent continuous hyperparameters, float32 scalars (leading axes when stacked for
    vmap). Build them with `Program.hparams(cfg)`: `one_minus_tau` is 1 - tau computed in float64 on
    the host and rounded once, as the constant program does, so a traced run is bitwise the
    constant one. alpha is the fixed temperature (the initial one with autotune); target_entropy
    is the resolved value (-|A| when the config has None)."""
    alpha: Any
    lr_q: Any
    lr_v: Any
    lr_theta: Any
    lr_phi: Any
    lr_alpha: Any
    tau: Any
    one_minus_tau: Any
    gamma: Any
    reward_scale: Any
    flow_weight_decay: Any
    target_entropy: Any


def _accumulate(ret, alive, stepped):
    """Evaluation returns after one step: add the reward of the episodes still running, then mark
    the ones this step ended. where, not multiply: a finished physics state may hold NaNs."""
    return ret + jnp.where(alive, stepped.reward, 0.0), alive & (stepped.done <= 0)


def _labels(params):
    out = {}
    for name, sub in params.items():
        if name == "policy":
            out[name] = {"theta": jax.tree_util.tree_map(lambda _: "theta", sub["theta"]),
                         "phi": jax.tree_util.tree_map(lambda _: "phi", sub["phi"])}
        else:
            out[name] = jax.tree_util.tree_map(lambda _, n=name: n, sub)
    return out


def make_optimizer(cfg: Config, hp: "HParams | None" = None) -> optax.GradientTransformation:
    """One multi_transform: V, Q, base policy theta, flows phi and alpha each with its own rate.

    cfg.optimizer_layout "flat": each group's Adam runs on one vector of all its leaves
    (optax.flatten) rather than leaf by leaf: the same elementwise arithmetic, so the same updates
    up to float rounding (equal after one update, ulp-level apart after a few;
    tests/test_optimizer.py), in fewer compiled kernels (XLA CPU, one hopper-sized update: 151 ->
    132 fusions for Gaussian SAC, 483 -> 407 with 5 radial flows, whose three small leaves per layer
    each get their own Adam kernels; `nfsac bench update --optimizer-layouts per_leaf,flat`). Why it
    may matter: on a GPU the update is latency-bound (docs/BENCHMARKS.md); not measured there yet.

    `hp` (HParams, traced): the learning rates are those values rather than the config's
    constants. The state layout is the same either way (Adam's state does not hold its rate), so
    one `init` serves both; the flow weight decay is then applied to the gradients by
    `Program.update` (identity in its place here, whose state is the same empty one)."""
    wrap = optax.flatten if cfg.optimizer_layout == "flat" else (lambda tx: tx)
    lr = cfg.lr_of if hp is None else (lambda group: getattr(hp, f"lr_{group}"))
    phi = optax.adam(lr("phi"))
    if cfg.flow_weight_decay > 0:
        decay = optax.add_decayed_weights(cfg.flow_weight_decay) if hp is None else optax.identity()
        phi = optax.chain(decay, phi)
    groups = {
        "theta": wrap(optax.adam(lr("theta"))),
        # optax.flatten cannot concatenate an empty group (no flows; no V with twin-Q critics)
        "phi": wrap(phi) if cfg.num_flows else phi,
        "q": wrap(optax.adam(lr("q"))),
        "v": wrap(optax.adam(lr("v"))) if cfg.critic == "v" else optax.adam(lr("v")),
        "log_alpha": optax.adam(lr("alpha")) if cfg.autotune else optax.set_to_zero(),
    }
    return optax.multi_transform(groups, _labels)


class Program:
    """Everything compiled for one config: init, iteration, segment, evaluate, rollout."""

    def __init__(self, cfg: Config, env=None):
        """`env`: an already built (time-limited) environment to use instead of envs.make(cfg.env)."""
        self.cfg = validate(cfg)
        self.eval_env = env if env is not None else envs.make(cfg.env, episode_length=cfg.episode_length)
        # train_resets "segment": restarts from a start cached per env, redrawn in `segment`
        self.train_env = envs.AutoReset(self.eval_env, starts="cached" if cfg.train_resets == "segment" else "fresh")
        self.obs_size = int(self.eval_env.observation_size)
        self.act_size = int(self.eval_env.action_size)
        self.policy = make_policy(cfg, self.act_size)
        self.critics = Critics(cfg.critic_hidden)
        self.tx = make_optimizer(cfg)
        self.target_entropy = -float(self.act_size) if cfg.target_entropy is None else float(cfg.target_entropy)
        # the in-training shape KL (analysis_every): only where the shape analysis applies
        # (shape.not_analysable: not TD3, which acts with its deterministic action plus fixed noise and
        # never trains its Gaussian head; a KL of those Gaussian samples would read ~0 and say nothing)
        self.analyses = cfg.analysis_every > 0 and not_analysable(cfg.algo) is None

    # ------------------------------------------------------------ hyperparameters
    def hparams(self, cfg: Config | None = None) -> HParams:
        """The HParams of `cfg` (default: this program's config; a sweep point's config gives that
        point's), as numpy float32 scalars."""
        import numpy as np

        cfg = self.cfg if cfg is None else cfg
        f = lambda x: np.asarray(x, np.float32)  # noqa: E731
        te = -float(self.act_size) if cfg.target_entropy is None else float(cfg.target_entropy)
        return HParams(alpha=f(cfg.alpha), lr_q=f(cfg.lr_of("q")), lr_v=f(cfg.lr_of("v")),
                       lr_theta=f(cfg.lr_of("theta")), lr_phi=f(cfg.lr_of("phi")), lr_alpha=f(cfg.lr_of("alpha")),
                       tau=f(cfg.tau), one_minus_tau=f(1.0 - cfg.tau), gamma=f(cfg.gamma),
                       reward_scale=f(cfg.reward_scale), flow_weight_decay=f(cfg.flow_weight_decay),
                       target_entropy=f(te))

    def _hp(self, hp):
        """The values the program uses: `hp` (traced) or, for None, the config's Python constants
        (the program compiled before hyperparameters were inputs, bit for bit)."""
        if hp is not None:
            return hp
        cfg = self.cfg
        return HParams(alpha=cfg.alpha, lr_q=cfg.lr_of("q"), lr_v=cfg.lr_of("v"), lr_theta=cfg.lr_of("theta"),
                       lr_phi=cfg.lr_of("phi"), lr_alpha=cfg.lr_of("alpha"), tau=cfg.tau,
                       one_minus_tau=1.0 - cfg.tau, gamma=cfg.gamma, reward_scale=cfg.reward_scale,
                       flow_weight_decay=cfg.flow_weight_decay, target_entropy=self.target_entropy)

    # ------------------------------------------------------------ state
    def init(self, key, hp: HParams | None = None) -> TrainState:
        """The initial state of one agent; `hp` (traced) sets the initial alpha, else the config."""
        cfg = self.cfg
        k_pi, k_q, k_v, k_env, key = jax.random.split(key, 5)
        log_alpha = (jnp.log(jnp.asarray(max(cfg.alpha, 1e-8), jnp.float32)) if hp is None
                     else jnp.log(jnp.maximum(jnp.asarray(hp.alpha, jnp.float32), jnp.float32(1e-8))))
        params = {
            "policy": self.policy.init(k_pi, self.obs_size),
            "q": self.critics.init_q(k_q, self.obs_size, self.act_size),
            "log_alpha": log_alpha,
        }
        if cfg.algo == "td3":
            target = {"q": params["q"], "policy": params["policy"]}
        elif cfg.critic == "v":
            params["v"] = self.critics.init_v(k_v, self.obs_size)
            target = {"v": params["v"]}
        else:
            target = {"q": params["q"]}
        env_state, evals = self._init_envs(k_env, params["policy"])
        return TrainState(
            params=params,
            target=target,
            opt_state=self.tx.init(params),
            env_state=env_state,
            replay=replay_lib.init(cfg.buffer_size, self.obs_size, self.act_size),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            ep_return=jnp.zeros((cfg.num_envs,), jnp.float32),
            nonfinite=jnp.full((len(WATCHED),), -1, jnp.int32),
            evals=evals,
        )

    @property
    def eval_cohorts(self) -> int:
        """Cohorts in flight with eval_mode overlap: enough segments to hold a whole episode."""
        return -(-self.eval_env.episode_length // self.cfg.iters_per_segment)

    def _init_envs(self, key, policy_params):
        """(training env states [num_envs]: `train_env.reset` of split(key, num_envs), EvalCohorts
        or None). With eval_mode overlap the cohorts start empty: no cohort is started before the
        first segment ends, so their episodes hold copies of the training envs' states, only there
        to be stepped (masked) in the batched step until `_rotate_cohorts` resets them. The init
        program thus holds one env reset (on MJX tasks a forward pass, seconds of compile) instead
        of a second one for states that are never read."""
        n = self.cfg.num_envs
        env_state = jax.vmap(self.train_env.reset)(jax.random.split(key, n))
        if self.cfg.eval_mode != "overlap":
            return env_state, None
        c, e = self.eval_cohorts, self.cfg.eval_episodes
        pick = jnp.arange(c * e) % n
        placeholders = jax.tree_util.tree_map(lambda x: x[pick].reshape((c, e) + x.shape[1:]), env_state)
        return env_state, EvalCohorts(
            env_state=placeholders,
            policy=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (c,) + x.shape), policy_params),
            ret=jnp.zeros((c, e), jnp.float32),
            alive=jnp.zeros((c, e), bool),
            started=jnp.full((c,), -1, jnp.int32),
            slot=jnp.zeros((), jnp.int32),
        )

    # ------------------------------------------------------------ acting
    def explore(self, params, obs, key):
        """The behaviour policy's action (training)."""
        if self.cfg.algo == "td3":
            a = self.policy.deterministic_action(params["policy"], obs)
            return jnp.clip(a + self.cfg.td3_explore_noise * jax.random.normal(key, a.shape), -1.0, 1.0)
        return self.policy.sample_and_log_prob(params["policy"], obs, key)[0]

    # ------------------------------------------------------------ one gradient update
    def update(self, params, target, opt_state, num_updates, batch, key, hp: HParams | None = None):
        """One gradient update. `hp` None: the config's constants; else the traced HParams."""
        cfg, q_fn, v_fn = self.cfg, self.critics.q, self.critics.v
        h = self._hp(hp)
        tx = self.tx if hp is None else make_optimizer(cfg, hp)
        sample_fn = self.policy.sample_and_log_prob
        k_next, k_pi = jax.random.split(key)

        if cfg.algo == "td3":
            det_fn = self.policy.deterministic_action
            q_loss, g_q = jax.value_and_grad(losses.td3_critic_loss)(
                params["q"], target["q"], target["policy"], batch, k_next, h.gamma, h.reward_scale,
                cfg.td3_target_noise, cfg.td3_noise_clip, det_fn, q_fn)
            pi_loss, g_pi = jax.value_and_grad(losses.td3_actor_loss)(params["policy"], params["q"], batch.obs, det_fn, q_fn)
            grads = {"policy": g_pi, "q": g_q, "log_alpha": jnp.zeros(())}
            upd, new_opt = tx.update(grads, opt_state, params)
            new_params = optax.apply_updates(params, upd)
            # Delayed policy: the actor (and the targets) move every td3_policy_delay updates only.
            act_now = (num_updates % cfg.td3_policy_delay) == 0
            keep = lambda new, old: jax.tree_util.tree_map(lambda n, o: jnp.where(act_now, n, o), new, old)
            new_params = dict(new_params, policy=keep(new_params["policy"], params["policy"]))
            inner = dict(new_opt.inner_states)
            for group in ("theta", "phi"):
                inner[group] = keep(new_opt.inner_states[group], opt_state.inner_states[group])
            new_opt = new_opt._replace(inner_states=inner)
            new_target = keep({"q": losses.polyak(target["q"], new_params["q"], h.tau, h.one_minus_tau),
                               "policy": losses.polyak(target["policy"], new_params["policy"], h.tau,
                                                       h.one_minus_tau)}, target)
            metrics = {"q_loss": q_loss, "pi_loss": pi_loss, "v_loss": jnp.zeros(()),
                       "alpha": jnp.zeros(()), "entropy": jnp.zeros(())}
            return new_params, new_target, new_opt, metrics

        alpha = jnp.exp(params["log_alpha"]) if cfg.autotune else jnp.asarray(h.alpha, jnp.float32)
        (pi_loss, (log_prob, q_new)), g_pi = jax.value_and_grad(losses.actor_loss, has_aux=True)(
            params["policy"], params["q"], batch.obs, k_pi, alpha, sample_fn, q_fn)
        grads = {"policy": g_pi, "log_alpha": jnp.zeros(())}
        v_loss = jnp.zeros(())
        if cfg.critic == "v":
            v_target = q_new - alpha * log_prob
            v_loss, grads["v"] = jax.value_and_grad(losses.value_loss)(params["v"], batch.obs, v_target, v_fn)
            q_loss, grads["q"] = jax.value_and_grad(losses.critic_loss_v)(
                params["q"], target["v"], batch, h.gamma, h.reward_scale, q_fn, v_fn)
        else:
            next_action, next_log_prob = sample_fn(params["policy"], batch.next_obs, k_next)
            q_loss, grads["q"] = jax.value_and_grad(losses.critic_loss_q)(
                params["q"], target["q"], batch, jax.lax.stop_gradient(next_action),
                jax.lax.stop_gradient(next_log_prob), alpha, h.gamma, h.reward_scale, q_fn)
        if cfg.autotune:
            grads["log_alpha"] = jax.grad(losses.alpha_loss)(params["log_alpha"], log_prob, h.target_entropy)
        if hp is not None:
            grads = self._decay_flows(grads, params, hp.flow_weight_decay)
        upd, new_opt = tx.update(grads, opt_state, params)
        new_params = optax.apply_updates(params, upd)
        tracked = "v" if cfg.critic == "v" else "q"
        new_target = {tracked: losses.polyak(target[tracked], new_params[tracked], h.tau, h.one_minus_tau)}
        metrics = {"q_loss": q_loss, "pi_loss": pi_loss, "v_loss": v_loss, "alpha": alpha,
                   "entropy": -jnp.mean(log_prob)}
        return new_params, new_target, new_opt, metrics

    @staticmethod
    def _decay_flows(grads, params, decay):
        """L2 weight decay of the flow parameters with a traced rate: g + decay * p, as optax's
        add_decayed_weights does in the constant program; exactly g where the rate is 0."""
        phi = jax.tree_util.tree_map(lambda g, p: jnp.where(decay > 0, g + decay * p, g),
                                     grads["policy"]["phi"], params["policy"]["phi"])
        return dict(grads, policy=dict(grads["policy"], phi=phi))

    # ------------------------------------------------------------ one iteration
    def updates(self, carry, replay, ready, env_steps, key, hp: HParams | None = None):
        """`updates_per_iter` gradient updates from `replay`, each kept only where `ready`; carry =
        (params, target, opt_state, num_updates, nonfinite). Returns (carry, per-update metrics);
        the first non-finite watched metric is recorded at `env_steps`. (The compiled iteration and
        the host runner's step both call it.)"""
        cfg = self.cfg

        def one_update(carry, k):
            params, target, opt_state, n_upd, nonfinite = carry
            k_batch, k_loss = jax.random.split(k)
            batch = replay_lib.sample(replay, k_batch, cfg.batch_size)
            new = self.update(params, target, opt_state, n_upd, batch, k_loss, hp)
            pick = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(ready, x, y), a, b)
            params, target, opt_state = pick(new[:3], (params, target, opt_state))
            m = new[3]
            bad = jnp.stack([~jnp.isfinite(m[name]) for name in WATCHED]) & ready
            nonfinite = jnp.where((nonfinite < 0) & bad, env_steps, nonfinite)
            return (params, target, opt_state, n_upd + ready.astype(jnp.int32), nonfinite), m

        return jax.lax.scan(one_update, carry, jax.random.split(key, cfg.updates_per_iter))

    def iteration(self, state: TrainState, _=None, hp: HParams | None = None):
        cfg = self.cfg
        key, k_act, k_rand, k_upd = jax.random.split(state.key, 4)

        # 1. act in num_envs environments
        obs = state.env_state.obs
        action = jnp.where(
            state.env_steps < cfg.start_steps,
            jax.random.uniform(k_rand, (cfg.num_envs, self.act_size), minval=-1.0, maxval=1.0),
            self.explore(state.params, obs, k_act),
        )
        evals = state.evals
        if evals is None:
            env_state = jax.vmap(self.train_env.step)(state.env_state, action)
        else:
            env_state, evals = self._step_with_cohorts(state.env_state, action, evals)

        # 2. store (s, a, r, s', terminal); s' is the true next obs, terminal excludes time limits
        done = env_state.done
        terminal = done * (1.0 - env_state.info["truncation"])
        replay = replay_lib.insert(state.replay, replay_lib.Transition(
            obs, action, env_state.reward, env_state.info["final_obs"], terminal))
        ep_return = state.ep_return + env_state.reward
        finished_sum, finished_count = jnp.sum(ep_return * done), jnp.sum(done)
        ep_return = ep_return * (1.0 - done)
        env_steps = state.env_steps + cfg.num_envs

        # 3. updates_per_iter gradient updates (only once the buffer holds a batch)
        ready = replay.size >= cfg.batch_size

        (params, target, opt_state, updates, nonfinite), m = self.updates(
            (state.params, state.target, state.opt_state, state.updates, state.nonfinite),
            replay, ready, env_steps, k_upd, hp)
        step_metrics = {name: jnp.mean(v) for name, v in m.items()}
        step_metrics.update(ready=ready.astype(jnp.float32), finished_sum=finished_sum,
                            finished_count=finished_count)
        new_state = TrainState(params, target, opt_state, env_state, replay, key, env_steps, updates,
                               ep_return, nonfinite, evals)
        return new_state, step_metrics

    def _step_with_cohorts(self, env_state, action, evals: EvalCohorts):
        """One batched step of the training envs and every evaluation episode in flight: one
        vmapped env.step over num_envs + C*E environments (on a GPU that costs what num_envs alone
        costs), then split back. The concatenate/split copies the env states (MJX data, a few KB
        per env; with train_resets "segment" twice that, each env's cached start included) every
        iteration; keeping both in one array would avoid that, not measured yet."""
        c, e = evals.ret.shape
        n = self.cfg.num_envs
        eval_action = jax.vmap(self.policy.deterministic_action)(evals.policy, evals.env_state.obs)
        flat = lambda x: x.reshape((c * e,) + x.shape[2:])
        both = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, flat(b)]), env_state, evals.env_state)
        both = jax.vmap(self.train_env.step)(both, jnp.concatenate([action, flat(eval_action)]))
        env_state = jax.tree_util.tree_map(lambda x: x[:n], both)
        ev = jax.tree_util.tree_map(lambda x: x[n:].reshape((c, e) + x.shape[1:]), both)
        return env_state, self._cohort_step_done(evals, ev)

    @staticmethod
    def _cohort_step_done(evals: EvalCohorts, stepped) -> EvalCohorts:
        ret, alive = _accumulate(evals.ret, evals.alive, stepped)
        return evals.replace(env_state=stepped, ret=ret, alive=alive)

    def _eval_reset(self, key):
        """The episode `evaluate` starts from `key` (eval_env.reset(key)), in an auto-resetting state
        so it can step in one batch with the training envs."""
        return self.train_env.adopt(self.eval_env.reset(key), jax.random.fold_in(key, 1))

    def _rotate_cohorts(self, evals: EvalCohorts, policy_params, env_steps, key):
        """Read out the cohort that finishes now and restart it with the current policy.
        Returns (evals, (mean return, std, env_steps of the evaluated policy or -1))."""
        k = evals.slot
        done_ret = evals.ret[k]
        result = (jnp.mean(done_ret), jnp.std(done_ret), evals.started[k])
        fresh = jax.vmap(self._eval_reset)(jax.random.split(key, self.cfg.eval_episodes))
        put = lambda stack, x: jax.tree_util.tree_map(lambda a, b: a.at[k].set(b), stack, x)
        evals = evals.replace(
            env_state=put(evals.env_state, fresh), policy=put(evals.policy, policy_params),
            ret=evals.ret.at[k].set(0.0), alive=evals.alive.at[k].set(True),
            started=evals.started.at[k].set(env_steps), slot=(k + 1) % evals.started.shape[0])
        return evals, result

    def drain(self, state: TrainState):
        """Finish every evaluation in flight (eval_mode overlap), stepping only those episodes.
        Returns (mean returns [C], stds [C], env_steps of each evaluated policy [C], -1 for none),
        oldest first. The training state is not changed (a resumed run continues them itself)."""
        evals = state.evals

        def running(carry):
            return (carry[0] < self.eval_env.episode_length) & jnp.any(carry[1].alive)

        def step(carry):
            t, ev = carry
            a = jax.vmap(self.policy.deterministic_action)(ev.policy, ev.env_state.obs)
            # no restarts: an episode is masked once it ends, and the state is discarded after
            stepped = jax.vmap(jax.vmap(self.train_env.step_no_restart))(ev.env_state, a)
            return t + 1, self._cohort_step_done(ev, stepped)

        _, evals = jax.lax.while_loop(running, step, (jnp.zeros((), jnp.int32), evals))
        order = (evals.slot + jnp.arange(evals.started.shape[0])) % evals.started.shape[0]
        return jnp.mean(evals.ret, 1)[order], jnp.std(evals.ret, 1)[order], evals.started[order]

    # ------------------------------------------------------------ evaluation
    def evaluate(self, policy_params, key):
        """`eval_episodes` deterministic episodes in parallel: (mean return, std of returns)."""
        n = self.cfg.eval_episodes
        states = jax.vmap(self.eval_env.reset)(jax.random.split(key, n))

        def step(carry):
            t, s, ret, alive = carry
            a = self.policy.deterministic_action(policy_params, s.obs)
            s = jax.vmap(self.eval_env.step)(s, a)
            return (t + 1, s, *_accumulate(ret, alive, s))

        def running(carry):
            # Stop once every episode has ended: early in training most end long before the limit,
            # and the masked steps after the end add nothing to the returns.
            return (carry[0] < self.eval_env.episode_length) & jnp.any(carry[3])

        init = (jnp.zeros((), jnp.int32), states, jnp.zeros((n,), jnp.float32), jnp.ones((n,), bool))
        _, _, returns, _ = jax.lax.while_loop(running, step, init)
        return jnp.mean(returns), jnp.std(returns)

    def rollout(self, policy_params, key, n: int, deterministic: bool = False):
        """n episodes from the policy: obs [n, T+1, o], alive [n, T+1] (False after the episode ended)."""
        k_reset, k_act = jax.random.split(key)
        states = jax.vmap(self.eval_env.reset)(jax.random.split(k_reset, n))

        def step(carry, k):
            s, alive = carry
            a = self.policy.act(policy_params, s.obs, k, deterministic)
            s2 = jax.vmap(self.eval_env.step)(s, a)
            alive2 = alive & (s.done <= 0)
            return (s2, alive2), (s2.obs, alive2, s2.reward)

        keys = jax.random.split(k_act, self.eval_env.episode_length)
        _, (obs, alive, rewards) = jax.lax.scan(step, (states, jnp.ones((n,), bool)), keys)
        obs = jnp.concatenate([states.obs[None], obs], axis=0).swapaxes(0, 1)
        alive = jnp.concatenate([jnp.ones((1, n), bool), alive], axis=0).swapaxes(0, 1)
        return obs, alive, rewards.swapaxes(0, 1)

    # ------------------------------------------------------------ policy shape during training
    def shape_kl(self, policy_params, replay, key):
        """The paper's KL between the standardised policy and N(0, I), averaged over
        `analysis_states` replay states with `analysis_samples` samples each, on the flow's output
        (before tanh), where a Gaussian policy gives 0. States go 50 at a time (lax.map), so the
        memory this needs stays small however many states and samples are asked for."""
        n = self.cfg.analysis_samples
        key, k_states = jax.random.split(key)
        obs = replay_lib.sample(replay, k_states, self.cfg.analysis_states).obs

        def one_state(args):
            o, k = args
            actions, log_probs = self.policy.sample_n(policy_params, o[None], k, n, squash=False)
            return analysis.kl_to_standard_normal(actions, log_probs)[0]

        keys = jax.random.split(key, obs.shape[0])
        # states with a dimension that cannot be standardised are NaN (analysis.kl_to_standard_normal): left out
        return jnp.nanmean(jax.lax.map(one_state, (obs, keys), batch_size=min(50, obs.shape[0])))

    def analyse_now(self, env_steps_after):
        """Whether the segment ending at `env_steps_after` crosses a multiple of analysis_every
        (never where the program computes no KL: analysis off, or TD3)."""
        every = self.cfg.analysis_every
        if not self.analyses:
            return jnp.zeros((), bool)
        before = env_steps_after - self.cfg.eval_every
        return (env_steps_after // every) > (before // every)

    # ------------------------------------------------------------ one segment
    def segment(self, state: TrainState, analyse=False, hp: HParams | None = None):
        """`iters_per_segment` iterations, then an evaluation (and, when `analyse`, the shape KL).
        `analyse` is a scalar bool that is the same for every seed (vmap it with in_axes None so
        lax.cond stays a real branch). `hp`: this agent's HParams (traced; vmap them with the
        state), None: the config's constants. Returns (state, metrics of scalars).
        train_resets "segment": first one reset per training env, its next start (the evaluation
        episodes in flight need none: they are masked once they end)."""
        if self.train_env.starts == "cached":  # (train_resets "segment", chosen in __init__)
            state = state.replace(env_state=jax.vmap(self.train_env.refresh)(state.env_state))
        state, m = jax.lax.scan(lambda s, _: self.iteration(s, hp=hp), state, None, length=self.cfg.iters_per_segment)
        key, k_eval = jax.random.split(state.key)
        state = state.replace(key=key)
        if state.evals is None:
            eval_return, eval_std = self.evaluate(state.params["policy"], k_eval)
            eval_steps = state.env_steps
        else:
            evals, (eval_return, eval_std, eval_steps) = self._rotate_cohorts(
                state.evals, state.params["policy"], state.env_steps, k_eval)
            state = state.replace(evals=evals)
            none = eval_steps < 0  # the first segments: no cohort has finished yet
            eval_return = jnp.where(none, jnp.nan, eval_return)
            eval_std = jnp.where(none, jnp.nan, eval_std)
        if self.analyses:
            kl = jax.lax.cond(jnp.asarray(analyse),
                              lambda: self.shape_kl(state.params["policy"], state.replay, jax.random.fold_in(k_eval, 1)),
                              lambda: jnp.asarray(jnp.nan, jnp.float32))
        else:  # off or TD3: not even compiled (a branch not taken still reserves its memory)
            kl = jnp.asarray(jnp.nan, jnp.float32)
        ready = m["ready"]
        update_iters = jnp.sum(ready)
        denom = jnp.maximum(update_iters, 1.0)
        out = {name: jnp.sum(m[name] * ready) / denom for name in METRICS}
        out.update(
            env_steps=state.env_steps,
            updates=state.updates,
            eval_return=eval_return,
            eval_return_std=eval_std,
            eval_env_steps=eval_steps,
            kl_to_gaussian=kl,
            train_return=jnp.sum(m["finished_sum"]) / jnp.maximum(jnp.sum(m["finished_count"]), 1.0),
            train_episodes=jnp.sum(m["finished_count"]),
            update_iters=update_iters,
            params_finite=jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(state.params)])),
            nonfinite=state.nonfinite,
        )
        return state, out


def build(cfg: Config) -> Program:
    return Program(cfg)


def make_train(cfg: Config):
    """`train(key, hparams=None) -> (final TrainState, metrics stacked over segments)`; pure: jit
    and vmap it (over keys, and over hparams like keys: `jax.vmap(train)(keys, hps)` with `hps` an
    HParams of stacked values, e.g. `nfsac_jax.sweep.agent_hparams`). hparams None: the config's
    values as compile-time constants (the program of before; a traced HParams of the same values
    gives the same bits). With eval_mode overlap the last evaluations are still in flight in the
    final state: `train.program.drain(state)` finishes them."""
    program = build(cfg)

    def train(key, hparams: HParams | None = None):
        state = program.init(key, hparams)
        ends = (jnp.arange(program.cfg.num_segments) + 1) * program.cfg.eval_every
        return jax.lax.scan(lambda s, end: program.segment(s, program.analyse_now(end), hparams), state, ends)

    train.program = program
    return train


def seed_keys(cfg: Config):
    """One key per seed, by fold_in: seed i's run does not depend on how many seeds run with it, and
    is seed first_seed + i of a larger run (runs of seeds 0..k-1 and k..n-1 merge into one: merge.py)."""
    base = jax.random.PRNGKey(cfg.seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(cfg.seeds) + cfg.first_seed)
