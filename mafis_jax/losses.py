"""The MAFIS objective: factorized inverse soft-Q learning (paper Eqs. 7 and 8).

With Q_tot(s, a) = sum_i k_i(s) Q_i(tau_i, a_i) and the factorized soft value

    V(s) = alpha * sum_i log sum_{a_i} exp(k_i(s) Q_i(tau_i, a_i) / alpha)       (Prop. 4.1)

MAFIS maximizes

    J = E_D[Q_tot(s, a) - gamma (1 - terminated) V(s')] - (1 - gamma) E_{s0}[V(s0)],

the last term estimated (IQ-Learn's telescoping trick) as
E_mu[V(s) - gamma (1 - terminated) V(s')] over any state distribution mu (the expert data
offline; half expert, half replay online). The loss is -J.

Offline MAFIS is a likelihood objective. When mu is the expert batch itself, the two
gamma (1 - terminated) V(s') terms are the same numbers with opposite signs and cancel
exactly, leaving -J = E_D[V(s) - Q_tot(s, a)]: with discrete actions, alpha times the summed
per-agent cross-entropy of softmax(k_i(s) Q_i(tau_i, .) / alpha) at the expert's actions;
with continuous actions, the negative log-likelihood of the energy-based policies
exp(k_i Q_i / alpha), its normalizer's gradient estimated from Langevin samples. Hence how
an episode's end is flagged (a time limit as truncation or as termination) cannot change an
offline run while the chi^2 term is off; s' reaches the continuous loss only through the L2
on V(s') and the gradient penalty at the s' samples. The authors' discrete learner computes
the same cancellation (LAMDA-RL/MAFIS ``mafis_discrete/src/learners/iq_learner.py`` 34-85 at
commit 8dcb069). Online, mu mixes in replay states and V(s') no longer cancels.

Continuous actions (Eq. 8): the logsumexp over actions has no closed form, but its
gradient does: grad_theta alpha log int exp(k_i Q_i / alpha) da = E_{a ~ pi_i}[grad_theta
k_i Q_i(a)], pi_i proportional to exp(k_i Q_i / alpha). So V is replaced by the surrogate
sum_i mean_j k_i(s) Q_i(o_i, a_ij) at Langevin samples a_ij (held constant), whose
gradient is the Monte-Carlo estimate of V's. Two regularizers (the authors'): a gradient
penalty mean(max(||grad_a Q_i / alpha|| - margin, 0)^2) at the samples, and L2 on the
Q_tot and per-sample V outputs.

All functions here act on arrays of network outputs (no networks), so they are checked
against brute force and numpy directly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

__all__ = [
    "factorized_soft_value",
    "factorized_soft_value_terms",
    "mix",
    "SoftTerms",
    "implicit_reward",
    "soft_iq_loss",
    "discrete_soft_terms",
    "discrete_loss",
    "sample_value",
    "continuous_soft_terms",
    "gradient_penalty",
    "chi2_penalty",
    "last_step",
    "continuous_loss",
    "masked_mean",
    "agent_soft_values",
    "monotone_mix",
    "mifq_soft_terms",
    "mifq_loss",
    "tanh_gaussian_log_prob",
    "actor_loss",
]


def masked_mean(x: jax.Array, mask: jax.Array | None) -> jax.Array:
    """Mean of ``x`` over entries where ``mask`` (broadcast to x) is True; 0 if none."""
    if mask is None:
        return jnp.mean(x)
    m = jnp.broadcast_to(mask, x.shape).astype(x.dtype)
    return jnp.sum(x * m) / jnp.maximum(jnp.sum(m), 1.0)


def factorized_soft_value_terms(
    q: jax.Array, k: jax.Array, alpha: jax.Array | float, avail_actions: jax.Array | None = None
) -> jax.Array:
    """Each agent's term of the factorized soft value: V_i = alpha * logsumexp_{a available}
    (k_i Q_i(a) / alpha), f32[..., n] (shapes and padding as :func:`factorized_soft_value`)."""
    x = k[..., None] * q / alpha
    if avail_actions is not None:
        avail = jnp.logical_or(avail_actions, ~jnp.any(avail_actions, axis=-1, keepdims=True))
        x = jnp.where(avail, x, -jnp.inf)
    return alpha * jax.nn.logsumexp(x, axis=-1)


def factorized_soft_value(
    q: jax.Array, k: jax.Array, alpha: jax.Array | float, avail_actions: jax.Array | None = None
) -> jax.Array:
    """V(s) = alpha * sum_i logsumexp_{a available}(k_i Q_i(a) / alpha).

    Equals alpha * log sum_{joint a} exp(Q_tot(s, a) / alpha) (Proposition 4.1).

    Args:
        q: f32[..., n, A] per-agent Q values.
        k: f32[..., n] mixer weights k_i(s) > 0.
        alpha: temperature (scalar).
        avail_actions: bool[..., n, A] or None (all available). An agent with no available
            action (e.g. a padded step) is treated as having all of them, so V stays finite;
            mask such steps out of the loss.
    Returns:
        f32[...].
    """
    return jnp.sum(factorized_soft_value_terms(q, k, alpha, avail_actions), axis=-1)


def mix(q_taken: jax.Array, k: jax.Array) -> jax.Array:
    """Q_tot = sum_i k_i Q_i: q_taken f32[..., n], k f32[..., n] -> f32[...]."""
    return jnp.sum(k * q_taken, axis=-1)


@struct.dataclass
class SoftTerms:
    """Per-transition quantities the objective needs; every field has the same shape [...]."""

    q_tot: jax.Array  # f32: Q_tot(s, a) at the data's joint action (unused for mu terms)
    v: jax.Array  # f32: V(s) (or its surrogate)
    v_next: jax.Array  # f32: V(s')
    terminated: jax.Array  # bool: s' is terminal
    mask: jax.Array  # bool: a real transition (not padding)


def implicit_reward(terms: SoftTerms, gamma: jax.Array | float) -> jax.Array:
    """r = Q_tot - gamma (1 - terminated) V(s'), per row of ``terms`` (the IQ-Learn reward)."""
    return terms.q_tot - gamma * (1.0 - terms.terminated.astype(jnp.float32)) * terms.v_next


def soft_iq_loss(
    expert: SoftTerms,
    mu: SoftTerms,
    gamma: jax.Array | float,
    replay_weight: float | None = None,
    num_expert: int | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """-J = -(E_D[Q_tot - gamma (1 - term) V(s')] - E_mu[V(s) - gamma (1 - term) V(s')]).

    E_mu is the masked mean over every row of ``mu``. With ``replay_weight`` w (online: the
    first ``num_expert`` rows of ``mu`` are the expert's, the rest replay) it is instead
    (1 - w) x the expert rows' masked mean + w x the replay rows' masked mean.

    Returns:
        (loss f32[], aux) with aux["expert_term"], aux["value_term"] (f32[]) and
        aux["implicit_reward"] (f32[...], r = Q_tot - gamma (1 - term) V(s') on ``expert``).
    """
    reward = implicit_reward(expert, gamma)
    expert_term = masked_mean(reward, expert.mask)
    per_row = mu.v - gamma * (1.0 - mu.terminated.astype(jnp.float32)) * mu.v_next
    if replay_weight is None:
        value_term = masked_mean(per_row, mu.mask)
    else:
        if num_expert is None:
            raise ValueError("soft_iq_loss: replay_weight needs num_expert (the expert rows of mu)")
        value_term = (1.0 - replay_weight) * masked_mean(per_row[:num_expert], mu.mask[:num_expert]) + (
            replay_weight * masked_mean(per_row[num_expert:], mu.mask[num_expert:])
        )
    loss = value_term - expert_term
    return loss, {"expert_term": expert_term, "value_term": value_term, "implicit_reward": reward}


def last_step(mask: jax.Array) -> jax.Array:
    """bool[B, T]: True at each episode's last valid step (``mask`` bool[B, T], valid steps first)."""
    after = jnp.concatenate([mask[:, 1:], jnp.zeros_like(mask[:, :1])], axis=1)
    return mask & ~after


def chi2_penalty(mu: SoftTerms, gamma: jax.Array | float) -> jax.Array:
    """E_mu[r^2] with r = Q_tot - gamma (1 - terminated) V(s') on the rows of ``mu``.

    IQ-Learn's chi^2 regularizer (Garg et al. 2021, its ``regularize`` option, computed over
    expert and policy rows alike): it keeps the implicit reward bounded where the linear
    objective alone is not, e.g. at replay states that only ever appear as s'. Not part of
    the paper's MAFIS loss; ``MafisConfig.chi2`` scales it (0 = off).

    Returns:
        f32[] the masked mean of r^2 over ``mu``'s rows.
    """
    return masked_mean(jnp.square(implicit_reward(mu, gamma)), mu.mask)


def discrete_soft_terms(
    q: jax.Array,
    k: jax.Array,
    actions: jax.Array,
    avail_actions: jax.Array | None,
    terminated: jax.Array,
    mask: jax.Array,
    alpha: jax.Array | float,
    k_value: jax.Array | None = None,
    k_next: jax.Array | None = None,
) -> SoftTerms:
    """Soft terms of whole episodes.

    Args:
        q: f32[B, T+1, n, A] Q_i(tau_i^t, .) for t = 0..T (T+1 includes the last obs).
        k: f32[B, T+1, n] k(s_t).
        actions: i32[B, T, n].
        avail_actions: bool[B, T+1, n, A] or None.
        terminated: bool[B, T]; mask: bool[B, T].
        k_value, k_next: f32[B, T+1, n] other draws of k (e.g. other dropout masks) for
            V(s_t) and V(s_{t+1}); None: ``k`` for both.
    Returns:
        SoftTerms of shape [B, T].
    """
    q_taken = jnp.take_along_axis(q[:, :-1], actions[..., None].astype(jnp.int32), axis=-1)[..., 0]
    if k_value is None and k_next is None:
        v = factorized_soft_value(q, k, alpha, avail_actions)  # [B, T+1]
        v_cur, v_next = v[:, :-1], v[:, 1:]
    else:
        kv = k if k_value is None else k_value
        kn = k if k_next is None else k_next
        av = (None, None) if avail_actions is None else (avail_actions[:, :-1], avail_actions[:, 1:])
        v_cur = factorized_soft_value(q[:, :-1], kv[:, :-1], alpha, av[0])
        v_next = factorized_soft_value(q[:, 1:], kn[:, 1:], alpha, av[1])
    return SoftTerms(
        q_tot=mix(q_taken, k[:, :-1]), v=v_cur, v_next=v_next, terminated=terminated, mask=mask
    )


def discrete_loss(
    q: jax.Array,
    k: jax.Array,
    actions: jax.Array,
    avail_actions: jax.Array | None,
    terminated: jax.Array,
    mask: jax.Array,
    alpha: jax.Array | float,
    gamma: jax.Array | float,
    mu: SoftTerms | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Eq. 7's loss -J on whole episodes (shapes as :func:`discrete_soft_terms`).

    ``mu``: soft terms of the batch that estimates (1 - gamma) E[V(s0)]; None = the same
    expert batch (offline MAFIS).
    """
    terms = discrete_soft_terms(q, k, actions, avail_actions, terminated, mask, alpha)
    return soft_iq_loss(terms, terms if mu is None else mu, gamma)


def sample_value(q_samples: jax.Array, k: jax.Array) -> jax.Array:
    """Per-sample mixed value sum_i k_i Q_i(o_i, a_ij): q f32[..., N, n], k f32[..., n] -> f32[..., N]."""
    return jnp.sum(k[..., None, :] * q_samples, axis=-1)


def continuous_soft_terms(
    q_data: jax.Array,
    k: jax.Array,
    q_samples: jax.Array,
    k_next: jax.Array,
    q_next_samples: jax.Array,
    terminated: jax.Array,
    mask: jax.Array,
) -> SoftTerms:
    """Soft terms of flat transitions with Eq. 8's sample surrogate for V.

    Args:
        q_data: f32[B, n] Q_i(o_i, a_i) at the data's actions.
        k: f32[B, n] k(s); k_next: f32[B, n] k(s').
        q_samples: f32[B, N, n] Q_i(o_i, a_ij) at samples of pi_i(. | s) (constants).
        q_next_samples: f32[B, N, n] the same at s'.
        terminated, mask: bool[B].
    Returns:
        SoftTerms of shape [B]; v = mean_j sum_i k_i Q_i(o_i, a_ij).
    """
    return SoftTerms(
        q_tot=mix(q_data, k),
        v=jnp.mean(sample_value(q_samples, k), axis=-1),
        v_next=jnp.mean(sample_value(q_next_samples, k_next), axis=-1),
        terminated=terminated,
        mask=mask,
    )


def gradient_penalty(grad_norms: jax.Array, margin: jax.Array | float, mask: jax.Array | None = None) -> jax.Array:
    """mean(max(||grad_a Q_i / alpha|| - margin, 0)^2): grad_norms f32[B, ...], mask bool[B]."""
    pen = jnp.square(jnp.maximum(grad_norms - margin, 0.0))
    if mask is not None:
        mask = mask.reshape(mask.shape + (1,) * (pen.ndim - mask.ndim))
    return masked_mean(pen, mask)


def continuous_loss(
    *,
    q_data: jax.Array,
    k: jax.Array,
    q_samples: jax.Array,
    k_next: jax.Array,
    q_next_samples: jax.Array,
    grad_norms: jax.Array,
    grad_norms_next: jax.Array,
    terminated: jax.Array,
    mask: jax.Array,
    gamma: jax.Array | float,
    grad_penalty: jax.Array | float,
    grad_penalty_margin: jax.Array | float,
    l2: jax.Array | float,
    num_expert: int | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Eq. 8's surrogate loss plus the authors' regularizers.

    loss = -J_hat + grad_penalty * (GP(s) + GP(s')) + l2 * (E_D[Q_tot^2] + E_mu[V_j(s)^2] + E_mu[V_j(s')^2])
    where V_j is the per-sample mixed value and GP the gradient penalty at the samples.

    Rows: offline (``num_expert`` None) every row is an expert transition and mu = D. Online,
    the first ``num_expert`` rows are the expert's and the rest replay (one concatenated
    batch, as the authors' ``train_MAFIS`` takes it): the expert term and the Q_tot L2 use
    the expert rows; the value term, the V L2 and both gradient penalties use every row.

    Args:
        q_data: f32[B, n] Q_i(o_i, a_i) at the data's actions.
        k, k_next: f32[B, n] k(s), k(s').
        q_samples, q_next_samples: f32[B, N, n] Q_i at the Langevin samples of s and s'.
        grad_norms, grad_norms_next: f32[B, N, n] ||grad_a Q_i(o_i, a_ij) / alpha|| at the
            samples of s and s' (differentiable w.r.t. the parameters).
        terminated, mask: bool[B].
        num_expert: how many leading rows are expert rows (static), or None.
    Returns:
        (loss f32[], aux) with every term as f32[] and ``implicit_reward`` f32[num_expert or B].
    """
    mu = continuous_soft_terms(q_data, k, q_samples, k_next, q_next_samples, terminated, mask)
    expert = mu if num_expert is None else jax.tree.map(lambda x: x[:num_expert], mu)
    iq, aux = soft_iq_loss(expert, mu, gamma)
    m = mask[:, None]
    l2_term = (
        masked_mean(jnp.square(expert.q_tot), expert.mask)
        + masked_mean(jnp.square(sample_value(q_samples, k)), m)
        + masked_mean(jnp.square(sample_value(q_next_samples, k_next)), m)
    )
    gp = gradient_penalty(grad_norms, grad_penalty_margin, mask)
    gp_next = gradient_penalty(grad_norms_next, grad_penalty_margin, mask)
    loss = iq + grad_penalty * (gp + gp_next) + l2 * l2_term
    aux = dict(aux, iq_loss=iq, grad_penalty=gp + gp_next, l2=l2_term)
    return loss, aux


# ---- MIFQ (Bui et al., NeurIPS 2024): per-agent soft values mixed by a monotone network ----


def agent_soft_values(q: jax.Array, avail_actions: jax.Array | None = None) -> jax.Array:
    """V_i = logsumexp_{a available} Q_i(tau_i, a) (temperature 1, no mixer weight inside).

    Args:
        q: f32[..., n, A]; avail_actions: bool[..., n, A] or None (all available; an agent
            with none available counts all of them, as :func:`factorized_soft_value`).
    Returns:
        f32[..., n].
    """
    if avail_actions is not None:
        avail = jnp.logical_or(avail_actions, ~jnp.any(avail_actions, axis=-1, keepdims=True))
        q = jnp.where(avail, q, -jnp.inf)
    return jax.nn.logsumexp(q, axis=-1)


def monotone_mix(x: jax.Array, w, linear: bool = False) -> jax.Array:
    """QMIX's monotone mixing network: |w2| . ELU(|w1|^T x + b1) + b2 (ELU dropped if ``linear``).

    Args:
        x: f32[..., n] per-agent values (Q_i at the taken actions, or V_i).
        w: :class:`~mafis_jax.types.MixWeights` of the same leading shape (the state
            hypernetworks' outputs): w1 f32[..., n, E], b1 f32[..., E], w2 f32[..., E], b2 f32[...].
        linear: identity instead of ELU; the mix is then sum_i k_i x_i + c with
            k_i = sum_e |w1_ie| |w2_e| >= 0 and c = b1 . |w2| + b2.
    Returns:
        f32[...]; non-decreasing in every x_i.
    """
    h = jnp.einsum("...n,...ne->...e", x, jnp.abs(w.w1)) + w.b1
    if not linear:
        h = jax.nn.elu(h)
    return jnp.sum(h * jnp.abs(w.w2), axis=-1) + w.b2


def mifq_soft_terms(
    q: jax.Array,
    weights,
    actions: jax.Array,
    avail_actions: jax.Array | None,
    terminated: jax.Array,
    mask: jax.Array,
    linear: bool = False,
) -> SoftTerms:
    """MIFQ's soft terms of whole episodes: Q_tot = M(Q_i(tau_i, a_i); s), V = M(V_i; s).

    Args:
        q: f32[B, T+1, n, A] Q_i(tau_i^t, .) for t = 0..T.
        weights: MixWeights of the states s_0..s_T (leading shape [B, T+1]).
        actions: i32[B, T, n]; avail_actions: bool[B, T+1, n, A] or None.
        terminated, mask: bool[B, T].
        linear: see :func:`monotone_mix`.
    Returns:
        SoftTerms of shape [B, T] (v = V_tot(s_t), v_next = V_tot(s_{t+1})).
    """
    q_taken = jnp.take_along_axis(q[:, :-1], actions[..., None].astype(jnp.int32), axis=-1)[..., 0]
    w_now = jax.tree.map(lambda x: x[:, :-1], weights)
    v = monotone_mix(agent_soft_values(q, avail_actions), weights, linear)  # [B, T+1]
    return SoftTerms(
        q_tot=monotone_mix(q_taken, w_now, linear), v=v[:, :-1], v_next=v[:, 1:],
        terminated=terminated, mask=mask,
    )


def mifq_loss(
    expert: SoftTerms, mu: SoftTerms, gamma: jax.Array | float, alpha: jax.Array | float
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """-E_D[Q_tot - y] + E_mu[V_tot(s) - y] + 1 / (4 alpha) E_mu[(Q_tot - y)^2], y = gamma (1 - term) V_tot(s').

    IQ-Learn's chi^2-regularized inverse soft-Q objective on the mixed values, masked by the
    rows' ``mask``; offline ``mu`` is the expert rows, online the expert + replay rows.

    Returns:
        (loss f32[], aux) with "expert_term", "value_term", "chi2" (f32[]) and
        "implicit_reward" (f32[...] on ``expert``).
    """
    loss, aux = soft_iq_loss(expert, mu, gamma)
    chi2 = chi2_penalty(mu, gamma)
    return loss + chi2 / (4.0 * alpha), dict(aux, chi2=chi2)


# ---- the adversarial update's actors (tanh-Gaussian, SAC-style) ---------------------------


def tanh_gaussian_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array, scale: jax.Array | float = 1.0) -> jax.Array:
    """log pi(a) of a = scale * tanh(u), u ~ N(mean, exp(log_std)^2), summed over the action dims.

    Args:
        u: f32[..., d] the pre-squash sample; mean, log_std: f32[..., d]; scale: action bound.
    Returns:
        f32[...]: the Gaussian log density of u minus sum_j log(scale * (1 - tanh(u_j)^2))
        (the change of variables, in the numerically stable form 2 (log 2 - u - softplus(-2u))).
    """
    z = (u - mean) * jnp.exp(-log_std)
    gauss = -0.5 * jnp.square(z) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)) + jnp.log(scale)
    return jnp.sum(gauss - log_det, axis=-1)


def actor_loss(q_tot: jax.Array, log_pi: jax.Array, alpha: jax.Array | float, mask: jax.Array) -> jax.Array:
    """E[alpha log pi(a | s) - Q_tot(s, a)], a ~ pi: the soft policy improvement step.

    Args:
        q_tot: f32[B, N] Q_tot at N joint actions drawn per state (differentiable in them).
        log_pi: f32[B, N] the joint log density sum_i log pi_i(a_i | o_i) of those actions.
        mask: bool[B] real rows.
    Returns:
        f32[].
    """
    return masked_mean(alpha * log_pi - q_tot, mask[:, None])
