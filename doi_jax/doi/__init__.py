"""DOI — Diverse Offline Imitation via Fenchel duality, trained fully on the device.

One file per concern:
  config.py        hyper-parameters (`DOIConfig`) and the named configs `default` / `paper`
  networks.py      flax.linen modules: MLP, skill-vmapped value net, tanh-Gaussian policy,
                   state classifier, discriminator ensemble
  classifier.py    the expert-vs-offline state classifier with a WGAN-GP penalty (R_E = logit)
  dice.py          Phase 1: the KL dual value loss and the normalised ratios η
  policy.py        η-weighted behaviour cloning of a tanh-Gaussian policy
  discriminator.py Phase 2: the skill discriminator q(z|Π(s)) and the DISDAIN ensemble bonus
  lagrange.py      Phase 3: the KL estimator φ_z (eq. 18) and the σ(μ_z) update
  trainer.py       composition: pre-compute, the DOI outer step, the chunked `lax.scan` run
"""
