"""Dataset collection beyond the Solo12 DOMINO path of doi_jax/collect.py.

- `doi_jax.collection.d4rl`: `doi collect --env walker2d|halfcheetah|ant --recipe random|medium|expert|mixture`,
  D4RL-like datasets from an expert trained by Brax's own PPO on the MJX env (config, recipes, files, command line).
- `doi_jax.collection.ppo_expert`: that PPO training (brax.training.agents.ppo.train, in resumable segments), its
  published hyper-parameters and the policy checkpoints it keeps (flax msgpack files).
- `doi_jax.collection.rollout`: the one compiled rollout program that evaluates checkpoints, measures the reference
  returns and writes every dataset row.

Importing this package (and `d4rl`) is cheap: JAX, brax and MuJoCo load when something runs.
"""
