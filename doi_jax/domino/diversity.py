"""DOMINO diversity: successor features, the repulsive intrinsic reward, and the Lagrange
multipliers that keep every skill near-optimal (the data collection of the DOI paper, Supplementary C).

Shapes: K skills, F features, rollouts `[T, E]`.
"""

from __future__ import annotations

import chex
import flax.struct
import jax
import jax.numpy as jnp
import optax
import envs._mjx  # noqa: F401  (mujoco.mjx without its warp warnings, before brax imports it)
from brax.training.acme import running_statistics

from doi_jax import nets


@flax.struct.dataclass
class SFState:
  """Successor features ψ̄ `[K, F]`: EMA of the per-skill mean of standardised features."""
  psi: jax.Array
  count: jax.Array                     # [] updates so far (the first one sets ψ̄ directly)
  phi_stats: running_statistics.RunningStatisticsState


def init_sf(num_skills: int, num_features: int) -> SFState:
  return SFState(psi=jnp.zeros((num_skills, num_features), jnp.float32), count=jnp.zeros((), jnp.int32),
                 phi_stats=running_statistics.init_state(jnp.zeros((num_features,), jnp.float32)))


def transform_features(phi, kind: str):
  if kind == "abs":
    return jnp.abs(phi)
  if kind == "identity":
    return phi
  raise ValueError(f"phi_transform must be 'abs' or 'identity', got {kind!r}")


def standardize_features(sf: SFState, phi):
  return running_statistics.normalize(phi, sf.phi_stats)


def per_skill_mean(x, skill, num_skills: int):
  """Mean of `x [T, E, ...]` over the steps of each skill (env e has skill[e]) -> `[K, ...]`."""
  w = jax.nn.one_hot(skill, num_skills, dtype=jnp.float32)                   # [E, K]
  total = jnp.einsum("ek,te...->k...", w, x)
  n = jnp.sum(w, axis=0) * x.shape[0]
  return total / jnp.maximum(n, 1.0).reshape((-1,) + (1,) * (total.ndim - 1))


def nearest_other(psi):
  """For each skill z: index j* of the nearest other skill and the distance `‖ψ̄_z − ψ̄_j*‖`."""
  d = jnp.linalg.norm(psi[:, None, :] - psi[None, :, :], axis=-1)           # [K, K]
  d = jnp.where(jnp.eye(psi.shape[0], dtype=bool), jnp.inf, d)
  j = jnp.argmin(d, axis=1)
  return j, jnp.min(d, axis=1)


def intrinsic_reward(psi, phi_hat, skill, scale: float = 1.0, eps: float = 1e-6):
  """`r_d = φ̂(s)·(ψ̄_z − ψ̄_j*) / ‖ψ̄_z − ψ̄_j*‖ · scale` — pure repulsion from the nearest skill.

  Args: psi `[K, F]`; phi_hat `[..., F]` standardised features; skill `[...]` int (broadcasts
  against phi_hat's leading dims). The division by the distance makes the reward scale
  independent of how far apart the skills already are (a unit direction in feature space).
  """
  chex.assert_rank(psi, 2)
  j, dist = nearest_other(psi)
  direction = (psi - psi[j]) / (dist[:, None] + eps)                          # [K, F]
  return scale * jnp.sum(phi_hat * direction[skill], axis=-1)


def update_sf(sf: SFState, phi, skill, decay: float) -> SFState:
  """Updates the feature statistics with `phi [T, E, F]` and ψ̄ with the per-skill means."""
  stats = running_statistics.update(sf.phi_stats, phi)
  phi_hat = running_statistics.normalize(phi, stats)
  mean = per_skill_mean(phi_hat, skill, sf.psi.shape[0])
  psi = jnp.where(sf.count == 0, mean, decay * sf.psi + (1.0 - decay) * mean)
  return SFState(psi=psi, count=sf.count + 1, phi_stats=stats)


# --- Lagrange multipliers ------------------------------------------------------------------------

@flax.struct.dataclass
class LagrangeState:
  """Logits λ `[K]` (λ_0 unused: skill 0 is purely extrinsic), return EMA v̄ `[K]`, Adam state."""
  logits: jax.Array
  v_bar: jax.Array
  count: jax.Array
  opt_state: optax.OptState


def lagrange_optimizer(lr: float):
  return optax.adam(lr)


def init_lagrange(num_skills: int, lr: float, init: float = 0.0) -> LagrangeState:
  logits = jnp.full((num_skills,), init, jnp.float32)
  return LagrangeState(logits=logits, v_bar=jnp.zeros((num_skills,), jnp.float32),
                       count=jnp.zeros((), jnp.int32), opt_state=lagrange_optimizer(lr).init(logits))


def constraint_slack(v_bar, alpha: float):
  """`v̄_z − α·v̄_0` for z ≥ 1 `[K−1]`, ≥ 0 when satisfied. Written `v̄_z − v̄_0 + (1 − α)|v̄_0|`,
  equal to the paper's form for v̄_0 > 0 and still "within a (1 − α) share of the target skill"
  when the task returns are negative (penalty terms), where α·v̄_0 would demand *more* than v̄_0."""
  return v_bar[1:] - v_bar[0] + (1.0 - alpha) * jnp.abs(v_bar[0])


def lagrange_loss(logits, v_bar, alpha: float):
  """`Σ_{z≥1} σ(λ_z)·(v̄_z − α·v̄_0)`. Descending it raises σ(λ_z) (more task weight) when
  skill z violates v̄_z ≥ α·v̄_0 and lowers it (more diversity) when z satisfies it.
  Returns (loss, {}) (the `nets.gradient_step` form)."""
  slack = jax.lax.stop_gradient(constraint_slack(v_bar, alpha))
  return jnp.sum(jax.nn.sigmoid(logits[1:]) * slack), {}


def update_lagrange(state: LagrangeState, returns, alpha: float, decay: float, lr: float,
                    clip: float) -> LagrangeState:
  """One step: v̄ ← EMA(per-skill extrinsic return `returns [K]`), then one Adam step on λ."""
  v_bar = jnp.where(state.count == 0, returns, decay * state.v_bar + (1.0 - decay) * returns)
  learner, _, _ = nets.gradient_step(nets.Learner(state.logits, state.opt_state), lagrange_optimizer(lr),
                                     lagrange_loss, v_bar, alpha)
  return LagrangeState(logits=jnp.clip(learner.params, -clip, clip), v_bar=v_bar, count=state.count + 1,
                       opt_state=learner.opt_state)


def extrinsic_weight(state: LagrangeState):
  """Weight of A_ext per skill `[K]`: 1 for skill 0, σ(λ_z) for z ≥ 1."""
  return jnp.concatenate([jnp.ones((1,)), jax.nn.sigmoid(state.logits[1:])])
