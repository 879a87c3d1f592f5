"""Hyper-parameters of a DOI run and the named configs `default` (2-core CPU), `paper`, and `d4rl_cpu` / `d4rl`
(the same two scales for the D4RL envs)."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from doi_jax.errors import UserError


@dataclasses.dataclass(frozen=True)
class DOIConfig:
  """Every hyper-parameter of `doi train` (override any on the command line: `--field value`)."""

  seed: int = 0
  """Seed of every random draw (initialisation, batches); the key of outer step t is fold_in(seed, t)."""
  num_skills: int = 5
  """|Z|, the number of skills (p(z) uniform); at least 2."""
  epsilon: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0)
  """KL budgets ε of the constraint φ_z ≤ ε; all values train at once (jax.vmap) in one program."""
  fixed_sigma: tuple[float, ...] = ()
  """If given: fixed-μ variant (Supplementary D), sweeps these values of σ(μ_z) instead of ε: in [0, 1] with
  `--skill-reward eq19` (the paper's sweep), in [σ(−mu_clip), 1] with expert-kl, where the discriminator term weighs
  (1 − σ)/σ."""
  variant: Literal["doi", "smodice-dagger"] = "doi"
  """`doi`, or `smodice-dagger` = skill-conditioned SMODICE without discriminator (σ(μ_z) ≡ 1)."""
  gamma: float = 0.99
  """Discount γ (SMODICE default)."""
  batch_size: int = 512
  """Transitions per gradient step (also the number of initial states per Phase-1 step)."""
  outer_steps: int = 350
  """N_outer: outer DOI iterations (Phase 1, 2, 3 each)."""
  grad_steps: int = 200
  """K: gradient steps per phase and outer iteration."""
  classifier_steps: int = 10000
  """Pre-compute: gradient steps of the expert-vs-offline state classifier."""
  expert_value_steps: int = 500000
  """Pre-compute: gradient steps of Phase 1 with R_E (gives V_E and η_E). SMODICE trains its value for 1M steps; with
  20000 the paper-scale π_E walked at |vx − 1| 0.15 m/s and 77 % of the data expert's return, with 100000 at 0.11-0.12
  and 87-89 %, with 500000 at 0.10 and 93 % (one H100, 1M rows: a 64 s pre-compute; experiments/results/paper_run_ve20k/). The run
  with 500000 (experiments/results/paper_run_pi_disc/): π_E at 0.12 and 86 %, every ε = 0 skill at 83-86 %; with the
  present defaults (experiments/results/paper_run/, an H200) 0.116 and 88.5 %, the ε = 0 skills at 86-89 %."""
  expert_policy_steps: int = 20000
  """Pre-compute: gradient steps of η_E-weighted BC (the SMODICE expert π_E)."""
  skill_policy_init: Literal["expert", "random"] = "expert"
  """How the skill policy π(a|s,z) starts: `expert` = every skill starts as the pre-computed π_E (its weights copied,
  each skill's one-hot input given π_E's constant input), so the in-loop weighted BC on η_z moves each skill away
  from a walking policy as far as its ratios ask; `random` = a fresh initialisation (the paper's). The policy does
  not feed back into η_z, so this changes only how many BC steps a skill needs to do what its η_z weights: on the
  CPU default the ε = 0 skills' |vx − 1| went from 0.66–0.88 (random) to π_E's level (docs/why_policies_walk.md)."""
  skill_value_init: Literal["zero", "random"] = "zero"
  """How the skill values V_z start: `random` = flax's initialisation (the paper's); `zero` = the output layer's
  weights and bias zero, so V_z ≡ 0 and, at σ = 1, e_z = log η_E: every skill starts with η_z = η_E, the optimum of
  ε = 0 (the skill reward log η_E is R_E shaped by V_E, so V_z's optimum there is a constant), and Phase 1 learns
  only what the discriminator term changes. A random V_z starts as a random shaping term that Phase 1's few steps do
  not remove. On the CPU Walker2d mixture the ε = 0 skills scored 23-63 (normalised) with `random` and 72-97 with
  `zero` (seed 0; no better at ε ≥ 0.5; experiments/results/d4rl_cpu/). On the CPU default's Solo12 data (same data,
  same machine, seed 0) `zero` kept ε ≤ 2 as it was (every skill walking, 99-111 % of the data expert) and at ε = 4
  made four skills walk at |vx − 1| 0.20-0.21 m/s instead of 0.47-0.49, with ψ distance 0.30 / 0.46 / 0.51 / 0.88
  (random: 0.44 / 0.46 / 0.56 / 0.75), base-height spread 1.0 / 1.7 / 2.8 / 5.6 mm (1.3 / 1.5 / 2.5 / 4.2) and
  return 106 / 104 / 100 / 96 % (106 / 104 / 104 / 87) for ε = 0 / 1 / 2 / 4. At paper scale the ε = 0 skills of a
  run with `random` stayed at 78 % where π_E reached 83 % (experiments/results/paper_run_ve20k/); with `zero` (and
  500000 V_E steps) they reached 83-86 % beside π_E's 86 %, but the ψ distance no longer rose at ε = 4
  (experiments/results/paper_run_pi_disc/; with the discriminator on the joint angles it rose again:
  disc_observations)."""
  bc_weight_clip: float = 0.0
  """If > 0: the weighted BC of π_E and of the skills weighs each row by min(η, C) instead of η (η has mean 1 over
  D_O; the ratios themselves, the discriminator's weights and every offline metric keep η). DICE ratios are heavy-
  tailed: on a Walker2d mixture η_E's effective sample size was 0.1-0.5 % of the rows, and π_E walked or fell by the
  seed (normalised 113 / 78 / 0.5 on seeds 0-2); with C = 10 (ESS 9 %, 83 % of the mass still on the expert's rows
  against 89 %) it scored 111 / 112 on seeds 1 / 2, and a whole run's skills walked (experiments/results/d4rl_cpu/).
  It biases the BC toward D_O, and where a few heavy rows carry a rare, needed action it costs π_E (HalfCheetah: 14.7
  against 92.0 on one seed; Solo12: |vx − 1| 0.58 against 0.23). 0 = off (SMODICE's); see ENV_TRAIN_ARGS."""
  bc_sampling: Literal["weighted", "resample"] = "resample"
  """How the policies' BC estimates E_{D_O}[w log π]: `weighted` = uniform rows, each weighed by w (SMODICE's);
  `resample` = rows drawn with probability ∝ w, unweighted (π_E's from all of D_O, each skill's from the outer
  step's statistics rows ∝ its own η_z). The objective is the same; where a few rows carry most of w (η_E's
  effective sample size 0.1-0.5 % of the rows on a Walker2d mixture) a uniform batch of 256 holds about one of
  them, and resampling removes that variance. w is η, or min(η, bc_weight_clip) if that is set. There π_E scored
  89 / 51 resampled against 78 / 0.5 weighted (seeds 1 / 2; the cap of 10: 111 / 112), on HalfCheetah 108 against
  100 (experiments/results/d4rl_cpu/). `paper` resamples the skills' BC (π_E's stays weighted: expert_bc_sampling):
  at ε ≥ 2 the skills' ratios have effective sample sizes of 0.0002-2.5 % of the rows, and weighted BC on uniform
  batches left a skill whose ratio mass was all on one data gait walking like π_E (experiments/results/
  paper_data_cpu_disc/); `default`, `d4rl_cpu` and `d4rl` keep `weighted`, with which they were measured."""
  expert_bc_sampling: Literal["weighted", "resample"] | None = "weighted"
  """bc_sampling for π_E's BC alone (None: bc_sampling's). `paper` has `--bc-sampling resample --expert-bc-sampling
  weighted`: the skills follow their ratios while π_E keeps the BC with which it met its targets at paper scale
  (|vx − 1| 0.116 m/s, 88.5 % of the data expert's return; experiments/results/paper_run/); on the Solo12 paper
  data with the small config π_E walked at |vx − 1| 0.19 m/s weighted and 0.26 resampled (2 CPU cores,
  experiments/results/paper_data_cpu_disc/)."""
  disc_observations: tuple[str, ...] = ("joint_pos",)
  """What the discriminator q(z|·) sees, by observation name: the columns whose name in the dataset's `obs_names`
  attribute is one of these, or starts with one of them and `_` (`joint_pos` = Solo12's twelve joint angles
  `joint_pos_0` … `joint_pos_11`; `joint` would also take `joint_vel_*`). No names (`default`, `d4rl`): the
  dataset's `disc_projection` attribute, else Π(s), as in the paper. Data that name none of these columns fall back
  to the same, with a note; `--disc-projection` overrides both. Why `paper` sets `joint_pos`: at paper scale on one
  GPU, with Π(s) = (vx, vy, ωz) every skill weighted the data's five gaits in about η_E's shares (they all track the
  command), and the skills differed online by ψ ≤ 0.36 and ≤ 0.8 mm of base height at every ε; on the joint angles
  (with `bc_sampling` resample) by ψ 0.40 / 0.98 / 1.81 / 1.57 and 0.5 / 0.6 / 2.3 / 3.1 mm at ε = 0 / 1 / 2 / 4,
  against the data's own skills' 1.88 and 2.6 mm (experiments/results/paper_run/). On the CPU default's data the
  same pair gave no cleaner trend (ψ 0.57 / 0.54 / 1.30 / 0.43, every skill walking;
  experiments/results/cpu_default_joint_resample_report.md), so `default` keeps Π(s)."""
  value_hidden: tuple[int, ...] = (256, 256)
  """Hidden sizes of the value nets V_z and V_E (ReLU)."""
  policy_hidden: tuple[int, ...] = (256, 256)
  """Hidden sizes of the tanh-Gaussian policies π(a|s,z) and π_E (ReLU)."""
  disc_hidden: tuple[int, ...] = (256, 256)
  """Hidden sizes of each discriminator q_i(z|Π(s)) of the ensemble (ReLU)."""
  classifier_hidden: tuple[int, ...] = (256, 256)
  """Hidden sizes of the state classifier c(Π(s)) (tanh, as SMODICE)."""
  value_lr: float = 3e-4
  """Adam learning rate of the value nets."""
  policy_lr: float = 3e-4
  """Adam learning rate of the policies."""
  disc_lr: float = 3e-4
  """Adam learning rate of the discriminators."""
  classifier_lr: float = 3e-4
  """Adam learning rate of the state classifier."""
  mu_lr: float = 1e-3
  """Adam learning rate of the Lagrange parameters μ_z (Phase 3)."""
  mu_init: float = 0.0
  """Initial μ_z (σ(0) = 0.5: imitation and diversity weighted equally)."""
  mu_clip: float = 10.0
  """|μ_z| ≤ mu_clip (σ within 4.5e-5 of 0 or 1), so μ can always come back."""
  gp_weight: float = 0.0
  """λ_gp of the classifier's WGAN-GP gradient penalty. SMODICE uses 10 (`--gp-weight 10` for its recipe); here 0:
  the penalty holds the logit's slope near 1 per std of Π, so leaving the rest state every episode starts from is
  worth a few nats and η_E's π_E stands. On data with a walking expert (the shipped solo12_cpu set, 320k rows, the
  paper config) π_E's |vx − 1| is 0.999 m/s with 10 and 0.234 with 0 (docs/why_policies_walk.md)."""
  expert_reward_scale: float = 1.0
  """κ in R_E = κ · logit c(Π(s)). 1 is SMODICE (logit ≈ log d_E/d_O at the Bayes optimum). The
  gradient penalty bounds the logit's range to a few nats, and η_E moves its mass onto a small
  expert share only for a wide range (experiments/expert_ratio_study.py: on 1/160 expert rows,
  an oracle R = g·is_expert puts 2 / 8 / 29 / 67 % of η's mass there for g = 2 / 4 / 6 / 8)."""
  expert_reward_gap: float = 0.0
  """If > 0: κ of R_E = κ · logit is set so that R_E on the expert's states exceeds R_E on D_O's episode starts by
  this many nats (κ = gap / (E_{D_E}[logit] − E_{s0}[logit]), logged as expert_reward/kappa); replaces
  expert_reward_scale. Every episode of D_O starts from a rest state that all behaviours share; at the KL optimum the
  expert's policy leaves it with a probability that rises with this gap (0.4 / 7 / 80 / 97 % for 1 / 4 / 8 / 10
  nats on a two-state model with 250-step episodes and 13 % walking episodes, docs/why_policies_walk.md). 0 = off.
  The gap reached is logged as expert_reward/start_gap (also with the option off)."""
  expert_reward_scale_max: float = 8.0
  """Largest κ that expert_reward_gap may set. Where the classifier barely tells the expert's states from the
  episode starts (an expert that stands, as in a short DOMINO run), g / δ explodes (κ = 265 on `make collect`'s
  data) and η_E collapses onto a single row; the cap keeps R_E = κ · logit within what the classifier resolves."""
  gp_warmup: float = 0.1
  """Share of classifier_steps over which λ_gp ramps up from 0 (lets BCE fix the logit's sign first)."""
  disdain_members: int = 8
  """M: discriminators in the DISDAIN ensemble (1 = no bonus)."""
  disdain_scale: float = 1.0
  """Scale of the DISDAIN bonus H[mean_i q_i] − mean_i H[q_i] added to log(|Z| q̄(z|s))."""
  disc_reward_scale: float = 10.0
  """Multiplier c of the discriminator term c·log(|Z| q̄)/|Z| (weighted (1 − σ)/σ under skill_reward expert-kl,
  1 − σ under eq19). c = 1 is the paper's. Under eq19, c = 1 made the skills' η contract to one common solution on
  our Solo12 data (mean pairwise ℓ1 of η_z 0.16 → 0.03 over a `default` run, discriminator at chance), and c = 10
  let them separate (ℓ1 1.4 / 1.9 / 2.0 for ε = 1 / 2 / 4). Under expert-kl, c = 1 separates them as much offline,
  but the CPU default's ε = 4 skills then walk alike (docs/why_policies_walk.md)."""
  skill_reward: Literal["expert-kl", "eq19"] = "expert-kl"
  """The skill reward. `expert-kl` (default): log η_E + (1 − σ)/σ·c·disc, which holds each skill within KL ε of the
  expert and spends the budget on the discriminator term alone. `eq19` (the paper's eq. 19): (1 − σ)·c·disc +
  σ·log η_E, which also pulls every skill toward the offline data as σ falls. Runs trained before this option existed
  used eq19. σ = σ(μ_z) is the skill's Lagrange weight, η_E the expert's ratio, disc the discriminator term. On the
  default data eq19's skills stand at ε ≥ 2; expert-kl's walk at every ε ≤ 2 (docs/why_policies_walk.md)."""
  log_ratio_clip: float = 20.0
  """|log η| ≤ this: ratios stay strictly positive and finite."""
  checkpoint_every: int = 10
  """Outer steps per host round trip: metrics are written and a checkpoint saved this often."""
  keep_checkpoints: int = 2
  """How many recent checkpoints to keep."""
  eval_chunk: int = 65536
  """Rows per chunk of the passes over many rows (statistics rows, the final ratios over D_O)."""
  ratio_rows: int = 65536
  """Rows of D_O that estimate, each outer step, η_z's normaliser E_{D_O}[exp(e_z)], φ_z and the
  logged diversity: the whole dataset when it has at most this many rows (exact), else this many
  drawn uniformly (with replacement) anew each outer step. Rewards and η of a batch are then
  computed on the batch's rows, so the cost of an outer step does not grow with |D_O|."""
  matmul_precision: Literal["highest", "high", "default"] = "highest"
  """jax_default_matmul_precision (`highest` avoids TF32 on GPUs, which hurts RL stability)."""

  def sweep(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(ε per sweep entry, fixed σ per entry or NaN = learned)."""
    nan = float("nan")
    if self.variant == "smodice-dagger":
      return (0.0,), (1.0,)
    if self.fixed_sigma:
      eps = self.epsilon if len(self.epsilon) == len(self.fixed_sigma) else (nan,) * len(self.fixed_sigma)
      return tuple(eps), tuple(self.fixed_sigma)
    return tuple(self.epsilon), (nan,) * len(self.epsilon)

  def validate(self) -> None:
    """Raises UserError naming the first bad field."""
    def opt(name: str) -> str:
      return "--" + name.replace("_", "-")

    def finite(name: str, low: float, *, strict: bool) -> None:
      v = getattr(self, name)
      if not (math.isfinite(v) and (v > low if strict else v >= low)):
        raise UserError(f"{opt(name)} {v}: must be a finite number {'>' if strict else '>='} {low:g}")

    if self.num_skills < 2:
      raise UserError(f"--num-skills {self.num_skills}: DOI needs at least 2 skills")
    if not self.epsilon and not self.fixed_sigma and self.variant == "doi":
      raise UserError("--epsilon: give at least one value")
    for e in self.epsilon:
      if not (e >= 0 and math.isfinite(e)):
        raise UserError(f"--epsilon {e}: the KL budget ε must be a finite number >= 0")
    for s in self.fixed_sigma:
      if not 0.0 <= s <= 1.0:
        raise UserError(f"--fixed-sigma {s}: σ(μ) must lie in [0, 1]")
      low = 0.5 * (1.0 - math.tanh(0.5 * self.mu_clip))  # σ(−mu_clip), the least σ a learned μ reaches
      if s < low and self.skill_reward == "expert-kl" and self.variant == "doi":
        raise UserError(f"--fixed-sigma {s}: with --skill-reward expert-kl (the default) the discriminator term "
                        f"weighs (1 − σ)/σ, {'infinite' if s == 0 else f'{(1 - s) / s:.3g}'} here; give a σ in "
                        f"[{low:.2g}, 1] (σ(−mu_clip)), or pass --skill-reward eq19 for the paper's fixed-σ sweep")
    for name in self.disc_observations:
      if not name.strip() or name != name.strip() or "," in name:
        raise UserError(f"--disc-observations {name!r}: an observation name (e.g. joint_pos), without spaces or "
                        "commas (several names: --disc-observations joint_pos joint_vel)")
    for name in ("batch_size", "outer_steps", "grad_steps", "checkpoint_every", "disdain_members",
                 "eval_chunk", "ratio_rows", "keep_checkpoints"):
      if getattr(self, name) < 1:
        raise UserError(f"{opt(name)} {getattr(self, name)}: must be >= 1")
    for name in ("classifier_steps", "expert_value_steps", "expert_policy_steps"):
      if getattr(self, name) < 1:
        raise UserError(f"{opt(name)} {getattr(self, name)}: must be >= 1")
    for f in dataclasses.fields(self):
      if f.name.endswith("_hidden"):
        sizes = getattr(self, f.name)
        if any(h < 1 for h in sizes):
          raise UserError(f"{opt(f.name)} {' '.join(map(str, sizes))}: every hidden size must be >= 1 "
                          f"(`{opt(f.name)}` with no sizes is a single linear layer)")
    for f in dataclasses.fields(self):
      if f.name.endswith("_lr"):
        finite(f.name, 0.0, strict=True)
    for name in ("expert_reward_scale", "expert_reward_scale_max", "log_ratio_clip", "mu_clip"):
      finite(name, 0.0, strict=True)
    for name in ("gp_weight", "disdain_scale", "disc_reward_scale", "expert_reward_gap", "bc_weight_clip"):
      finite(name, 0.0, strict=False)
    if not math.isfinite(self.mu_init):
      raise UserError(f"--mu-init {self.mu_init}: must be a finite number")
    if not 0.0 <= self.gp_warmup <= 1.0:
      raise UserError(f"--gp-warmup {self.gp_warmup}: the share of --classifier-steps must lie in [0, 1]")
    if not 0.0 < self.gamma < 1.0:
      raise UserError(f"--gamma {self.gamma}: must lie in (0, 1)")


PAPER = DOIConfig()
"""The paper's scale: 350 outer × 200 gradient steps per phase, batch 512, 5 skills, 256-256 nets. Departures (measured
in docs/why_policies_walk.md, docs/IMPLEMENTATION.md): λ_gp 0, V_E trained 500000 steps, skills that start as π_E
with V_z ≡ 0, the skill reward eq. 19 / σ and its discriminator term × 10, the discriminator on the joint angles
(disc_observations) and the skills' BC on rows drawn ∝ η_z (bc_sampling); `--gp-weight 10 --skill-policy-init random
--skill-value-init random --skill-reward eq19 --disc-reward-scale 1 --disc-observations --bc-sampling weighted` is
the paper's recipe."""

DEFAULT = dataclasses.replace(
    PAPER,
    batch_size=256, outer_steps=40, grad_steps=100,
    classifier_steps=1500, expert_value_steps=2000, expert_policy_steps=60000,
    value_hidden=(64, 64), policy_hidden=(64, 64), disc_hidden=(64, 64), classifier_hidden=(64, 64),
    value_lr=1e-3, disc_lr=1e-3, mu_lr=5e-3, checkpoint_every=10, skill_value_init="random",
    disc_observations=(), bc_sampling="weighted", expert_bc_sampling=None)
"""Finishes in about 2.5 min on 2 CPU cores on the default collection's 320k rows (small nets, fewer steps; the
larger value/discriminator learning rates make up for the 9× fewer outer steps × K). π_E gets 60000 BC steps of its
64-64 net (|vx − 1| 0.40–0.53 over three seeds with 15000, 0.235 with 60000: docs/why_policies_walk.md), and the
skills start from it. V_z starts random: the README's CPU results were measured so; `--skill-value-init zero`
(`paper`'s) did as well or better on one seed (see skill_value_init). The discriminator sees Π(s) and the BC is
weighted (`paper`'s joint angles and resampled skill BC: see disc_observations)."""

D4RL_CPU = dataclasses.replace(DEFAULT, expert_value_steps=50000)
"""`default` for the D4RL envs on 2 CPU cores: V_E trained 25× as long (about 25 s more). Their 1000-step episodes
all start from the reset state, where the expert's first actions must outweigh the random episodes'; with 2000 V_E
steps π_E scored 15-110 (normalised) on a HalfCheetah mixture over three seeds, with 50000 92-110 over five
(experiments/results/d4rl_cpu/). On Solo12 the longer V_E changes little (π_E |vx − 1| 0.222-0.233 against
0.234-0.236), but `default`'s documented results were measured without it."""

D4RL = dataclasses.replace(PAPER, classifier_steps=1500, classifier_hidden=(64, 64), disc_observations=(),
                           bc_sampling="weighted", expert_bc_sampling=None, expert_policy_steps=90000)
"""`paper` for the D4RL envs (a GPU): the state classifier of `default` (64-64, 1500 steps). The classifier sees the
whole observation there; `paper`'s 256-256 classifier trained 10000 steps separates the expert's states so sharply
that η_E collapses onto a handful of rows (effective sample size < 0.05 %) and π_E scored 30 on the CPU
HalfCheetah mixture, against 93 / 113 / 114 (seeds 0 / 1 / 2) with this one (experiments/results/d4rl_cpu/). The
discriminator sees the datasets' `disc_projection` (x velocity, torso height and pitch) and the BC is weighted, as in
the CPU measurements. π_E gets 90000 weighted-BC steps (`paper`: 20000), as many as an ε = 0 skill gets in all (π_E's
20000 + 350 × 200 in the loop): on a 240k-row mixture of the GPU HalfCheetah run's last checkpoint (1509.5; CPU, V_E 50000 steps,
16 episodes) π_E scored 61.7 with 20000 and 98.9 with 90000 (BC on the expert rows: 102.1 / 103.3), and on the GPU
mixtures, trained with 20000, π_E scored 79.8 (HalfCheetah) and 96.2 (Walker2d) against its ε = 0 skills' 97.9-100.4
and 101.8-101.9 (experiments/results/d4rl_cpu/halfcheetah_gpuexpert_bc_steps/, experiments/results/d4rl/). With 90000,
π_E scored 105.5 on the GPU HalfCheetah mixture of PPO's best checkpoint, its ε = 0 skills 93.9-104.6, and Ant's
107.1 (experiments/results/d4rl/halfcheetah/doi_best/, experiments/results/d4rl/ant/doi/)."""

NAMED = {"default": DEFAULT, "paper": PAPER, "d4rl": D4RL, "d4rl_cpu": D4RL_CPU}

ENV_TRAIN_ARGS: dict[str, tuple[str, ...]] = {"walker2d": ("--bc-weight-clip", "10")}
"""`doi train` options measured to matter for one env beyond its named config, which `doi collect --env NAME` prints
in its next command (and experiments/gpu_d4rl_pipeline.sh passes). Walker2d: η's effective sample size is 0.1-0.5 %
of the rows, and its BC walks or falls by the seed; with min(η, 10) π_E and every skill of ε ≤ 2 walk on two seeds
of the CPU mixture (experiments/results/d4rl_cpu/). The same cap cost π_E on HalfCheetah (14.7 against 92.0 on one
seed) and on Solo12 (|vx − 1| 0.58 against 0.23), so it is not in a named config."""


def env_train_args(env: str | None) -> tuple[str, ...]:
  """The extra `doi train` options of ENV_TRAIN_ARGS for `env` (none for an env without any)."""
  return ENV_TRAIN_ARGS.get(env or "", ())


BEFORE_FIELD = {"skill_reward": "eq19", "skill_policy_init": "random", "skill_value_init": "random",
                "bc_weight_clip": 0.0, "bc_sampling": "weighted",
                "expert_bc_sampling": None, "disc_observations": []}
"""Fields added since runs were first recorded, with the value that a record lacking them was trained under."""


def with_recorded_defaults(config: dict) -> dict:
  """A recorded config (a run's config.json `config`) with the fields it predates set to what it ran under."""
  return {**BEFORE_FIELD, **config}
