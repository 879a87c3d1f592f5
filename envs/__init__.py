"""MJX environments in the `brax.envs.base.Env` interface."""
