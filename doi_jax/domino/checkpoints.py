"""DOMINO's checkpoints: training/policies/<iteration> (what the dataset mixture acts with),
training/resume/<iteration> (the whole TrainState, exact resume) and training/resume_portable/<iteration>
(the learners without the env state, a few MB: resumable on another machine with fresh env resets)."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from doi_jax import runs


def _manager(path: Path, keep, read_only: bool = False):
  import logging
  import orbax.checkpoint as ocp
  if not read_only:
    return ocp.CheckpointManager(path.absolute(), options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True))
  absl = logging.getLogger("absl")  # read_only makes orbax log warnings that mean nothing here
  level = absl.level
  absl.setLevel(max(level, logging.ERROR))
  try:
    return ocp.CheckpointManager(path.absolute(), options=ocp.CheckpointManagerOptions(read_only=True, create=False))
  finally:
    absl.setLevel(level)


def policy_tree(state: TrainState):
  return {"actor": state.params["actor"], "normalizer": state.normalizer}


def learner_tree(state: TrainState):
  """Everything of a TrainState but the env state: a few MB, what `resume_portable/` keeps."""
  return {"params": state.params, "opt_state": state.opt_state, "normalizer": state.normalizer, "sf": state.sf,
          "lagrange": state.lagrange, "key": state.key, "iteration": state.iteration}


class Checkpoints:
  """training/policies/<iteration> (actor + normaliser, all kept: the dataset mixture),
  training/resume/<iteration> (the whole TrainState, only the latest kept) and
  training/resume_portable/<iteration> (the learners without the env state — small enough to move
  between machines; resuming from it restarts the envs from fresh resets)."""

  def __init__(self, root: Path, read_only: bool = False):
    """read_only: only policies/ is opened, and nothing is created or changed (e.g. the checkpoints shipped in the
    package, which may sit in a folder the user cannot write)."""
    self.root = Path(root)
    self.policies = _manager(self.root / "policies", None, read_only)
    self.resume = None if read_only else _manager(self.root / "resume", 1)
    self.portable = None if read_only else _manager(self.root / "resume_portable", 1)

  def save_policy(self, state: TrainState, step: int):
    import orbax.checkpoint as ocp
    if step not in self.policies.all_steps():
      self.policies.save(step, args=ocp.args.StandardSave(jax.device_get(policy_tree(state))))
      self.policies.wait_until_finished()

  # The env state holds zero-size arrays (e.g. mjx.Data.act of a model without actuator
  # states), which orbax refuses; the resume checkpoint stores the non-empty leaves by index.
  def save_resume(self, state: TrainState, step: int):
    import orbax.checkpoint as ocp
    if step not in self.resume.all_steps():
      self.resume.save(step, args=ocp.args.StandardSave(runs.nonempty_leaves(state)))
      self.resume.wait_until_finished()
    if step not in self.portable.all_steps():
      self.portable.save(step, args=ocp.args.StandardSave(jax.device_get(learner_tree(state))))
      self.portable.wait_until_finished()

  def restore_portable(self, trainer, abstract_state, shardings):
    """The latest portable checkpoint with fresh env resets (keyed by the restored key and iteration), or None."""
    import orbax.checkpoint as ocp
    step = self.portable.latest_step()
    if step is None:
      return None
    target = runs.restore_target(learner_tree(abstract_state))
    got = self.portable.restore(step, args=ocp.args.StandardRestore(target))
    env_key = jax.random.fold_in(jnp.asarray(got["key"]), int(got["iteration"]))
    from doi_jax.domino.trainer import init_env_carry
    env = jax.jit(lambda k: init_env_carry(trainer.env, k, trainer.cfg.num_envs),
                  out_shardings=shardings.env)(env_key)
    state = abstract_state.replace(env=env, **got)
    return jax.device_put(state, shardings)

  def restore_resume(self, abstract_state):
    import orbax.checkpoint as ocp
    step = self.resume.latest_step()
    if step is None:
      return None
    got = self.resume.restore(step, args=ocp.args.StandardRestore(runs.nonempty_leaves(abstract_state)))
    return runs.from_nonempty_leaves(abstract_state, got,
                                     lambda x: jax.device_put(jnp.zeros(x.shape, x.dtype), x.sharding))

  def restore_policy(self, abstract_tree, step: int):
    import orbax.checkpoint as ocp
    return self.policies.restore(step, args=ocp.args.StandardRestore(runs.restore_target(abstract_tree)))

  def close(self):
    for m in (self.policies, self.resume, self.portable):
      if m is not None:
        m.close()
