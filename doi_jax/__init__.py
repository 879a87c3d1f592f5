"""doi-jax: Diverse Offline Imitation (DOI) in JAX, with a MuJoCo MJX Solo12 quadruped."""

__version__ = "0.1.0"
