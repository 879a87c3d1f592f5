"""Run exported DOI policies with NumPy alone: the reader of the files `doi export` writes.

This module imports nothing but NumPy and the standard library, so it runs on a robot's computer without JAX, flax
or MuJoCo; it can also be copied there on its own (`doi_jax/deploy.py` has no other dependency on the project).

    from doi_jax import deploy
    policies = deploy.load("runs/mine/export/policies.npz")
    print(policies.names)                  # ('expert', 'eps=0/skill=0', ..., 'eps=1/skill=4')
    act = policies["eps=1/skill=2"]
    a = act(obs)                           # obs [..., D] float -> action [..., A] in (-1, 1), deterministic
    a = act(obs, noise=rng.standard_normal(act.act_dim))   # a sample of the stochastic policy
    policies.meta["control"]               # what to do with the action on this env (see below)

    ctrl = deploy.JointTargetController(policies, "eps=1/skill=2")   # Solo12: sensor readings -> joint targets
    target = ctrl(lin_vel=v, ang_vel=w, gravity=g, joint_angles=q, joint_vel=dq)

    python -m doi_jax.deploy FILE          # what a file holds: policies, observation layout, control

The file (`.npz`, a zip of `.npy` arrays, written by `doi export`; read with `allow_pickle=False`):
  meta            a 0-d NumPy unicode string (dtype '<U…', 4 bytes per character): JSON with `format`
                  ("doi-jax-policies"), `format_version`, `obs_dim`, `act_dim`, `policies` (one entry per policy:
                  name, kind "expert" | "skill", epsilon, fixed_sigma, skill, num_layers), `output` (how the last
                  layer becomes an action), `observation` (names of the entries in order, and what they are),
                  `control` (the env's control period, action → actuator mapping and actuators), `env`,
                  `env_settings`, where it came from (`source`), `check` (how far the NumPy policies were from the
                  trained ones, on how many observations of which kind) and `notes`.
  obs_mean, obs_std   f32[D]: the policy sees (obs - obs_mean) / obs_std.
  p{k}_w{i}, p{k}_b{i}  f32 kernel [in, out] and bias [out] of layer i of policy k (the order of `policies`).
                  Hidden layers apply ReLU; the last layer has 2·A outputs: the pre-tanh mean (first A) and the log
                  standard deviation (last A). The skill's one-hot input of the trained network is folded into the
                  first layer's bias, so every policy is a plain MLP of the normalised observation.
  action = tanh(clip(mean, -mean_clamp, mean_clamp) + exp(clip(log_std, lo, hi)) · noise), noise = 0 for the
  deterministic policy (what `doi eval` runs).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

FORMAT = "doi-jax-policies"
FORMAT_VERSION = 1


class PolicyFileError(ValueError):
  """A policy file that cannot be used; the message names the file and what is wrong."""


class Policy:
  """One exported policy: `policy(obs [..., D], noise=None) -> action [..., A]` in (-1, 1), NumPy float32."""

  def __init__(self, name: str, layers: list[tuple[np.ndarray, np.ndarray]], obs_mean: np.ndarray,
               obs_std: np.ndarray, act_dim: int, mean_clamp: float, log_std_range: tuple[float, float],
               info: Mapping[str, Any] | None = None):
    self.name = name
    self.layers = layers
    self.obs_mean, self.obs_std = obs_mean, obs_std
    self.obs_dim, self.act_dim = int(obs_mean.shape[0]), int(act_dim)
    self.mean_clamp, self.log_std_range = float(mean_clamp), (float(log_std_range[0]), float(log_std_range[1]))
    self.info = dict(info or {})

  def __repr__(self) -> str:
    sizes = [self.obs_dim] + [int(w.shape[1]) for w, _ in self.layers]
    return f"Policy({self.name!r}, layers {'-'.join(map(str, sizes))}, actions {self.act_dim})"

  def distribution(self, obs) -> tuple[np.ndarray, np.ndarray]:
    """(mean, log_std) of the pre-tanh Gaussian, each [..., A], clipped as the trained network clips them.
    ValueError for an observation of the wrong size or with non-finite entries (a sensor fault should not become
    an action)."""
    x = np.asarray(obs, np.float32)
    if x.shape[-1:] != (self.obs_dim,):
      raise ValueError(f"policy {self.name!r}: observation has shape {x.shape}; expected [..., {self.obs_dim}]")
    if not np.all(np.isfinite(x)):
      bad = np.flatnonzero(~np.all(np.isfinite(x.reshape(-1, self.obs_dim)), axis=0))
      raise ValueError(f"policy {self.name!r}: observation entries {bad.tolist()} are not finite")
    x = (x - self.obs_mean) / self.obs_std
    for i, (w, b) in enumerate(self.layers):
      x = x @ w + b
      if i + 1 < len(self.layers):
        x = np.maximum(x, 0.0)
    mean, log_std = x[..., :self.act_dim], x[..., self.act_dim:]
    return (np.clip(mean, -self.mean_clamp, self.mean_clamp),
            np.clip(log_std, self.log_std_range[0], self.log_std_range[1]))

  def __call__(self, obs, noise=None) -> np.ndarray:
    """The action for `obs` [..., D]: deterministic (tanh of the mean) without `noise`, else a sample with
    `noise` standard-normal draws of the action's shape [..., A]."""
    mean, log_std = self.distribution(obs)
    if noise is None:
      return np.tanh(mean)
    noise = np.asarray(noise, np.float32)
    if noise.shape != mean.shape:
      raise ValueError(f"policy {self.name!r}: noise has shape {noise.shape}; expected the action's {mean.shape}")
    if not np.all(np.isfinite(noise)):  # NaN would become a NaN action, ±inf a saturated one
      bad = np.flatnonzero(~np.all(np.isfinite(noise.reshape(-1, self.act_dim)), axis=0))
      raise ValueError(f"policy {self.name!r}: noise entries {bad.tolist()} are not finite")
    return np.tanh(mean + np.exp(log_std) * noise)


class PolicySet(Mapping[str, Policy]):
  """The policies of one file by name (a read-only mapping), and the file's metadata `meta`."""

  def __init__(self, path: Path, meta: dict, policies: dict[str, Policy]):
    self.path, self.meta, self._policies = path, meta, policies

  def __getitem__(self, name: str) -> Policy:
    try:
      return self._policies[name]
    except KeyError:
      raise KeyError(f"{self.path}: no policy {name!r}; it has {', '.join(self._policies)}") from None

  def __iter__(self) -> Iterator[str]:
    return iter(self._policies)

  def __len__(self) -> int:
    return len(self._policies)

  @property
  def names(self) -> tuple[str, ...]:
    return tuple(self._policies)

  def __repr__(self) -> str:
    return f"PolicySet({str(self.path)!r}, {len(self)} policies, env {self.meta.get('env')!r})"


class JointTargetController:
  """The robot's side of a policy whose actions are joint position targets (Solo12): builds the observation from
  sensor readings in the file's layout, keeps the previous action and the command, and returns the joint targets
  (default_pose + action_scale · action, clipped to each actuator's ctrlrange) for the PD loop.

      ctrl = deploy.JointTargetController(deploy.load(FILE), "eps=1/skill=2")
      ctrl.reset()                                   # at the start of an episode: previous action 0
      target = ctrl(lin_vel=v_base, ang_vel=w_base, gravity=g_base, joint_angles=q, joint_vel=dq)

  Readings: the base's linear (m/s) and angular (rad/s) velocity in the base frame, the unit vector of gravity in
  the base frame (norm 1, not m/s²), the absolute joint angles (rad; the controller subtracts default_pose, which
  the observation's joint_pos entries are relative to) and joint velocities, both in the file's joint_order.

  The command: the velocity command the observation carries, the data's (`env_settings.fixed_command`) unless
  given. Policies trained on data with one fixed command (as `doi collect` makes them) have never seen another
  one and do not follow it: a command other than the data's is refused unless `allow_other_command=True`
  (`set_command` changes it between calls, with the same check). The robot's actuator lag is the robot's own:
  the controller adds none. `noise_rng` (a numpy Generator): sampled actions instead of deterministic ones.
  """

  READINGS = ("lin_vel", "ang_vel", "gravity", "joint_angles", "joint_vel")
  _GROUP = {"joint_angles": "joint_pos"}  # reading -> its observation entries

  def __init__(self, policies: PolicySet, name: str, command=None, noise_rng=None,
               allow_other_command: bool = False):
    m = policies.meta
    c = m.get("control") or {}
    where = str(policies.path)
    if "default_pose" not in c or "action_scale" not in c:
      raise PolicyFileError(f"{where}: its control entry maps actions to "
                            f"{'nothing stated' if not c else 'something other than joint targets'}; "
                            "JointTargetController needs default_pose and action_scale (a Solo12 file)")
    self.policy = policies[name]
    names = list((m.get("observation") or {}).get("names") or [])
    if len(names) != self.policy.obs_dim:
      raise PolicyFileError(f"{where}: `meta.observation.names` has {len(names)} names for "
                            f"{self.policy.obs_dim} observation entries")
    self.slices: dict[str, np.ndarray] = {}
    for group in ("lin_vel", "ang_vel", "gravity", "joint_pos", "joint_vel", "last_action", "command"):
      idx = [i for i, n in enumerate(names) if n.rsplit("_", 1)[0] == group]
      if not idx:
        raise PolicyFileError(f"{where}: no `{group}_*` entries in the observation names")
      self.slices[group] = np.asarray(idx)
    self.default_pose = np.asarray(c["default_pose"], np.float32)
    if self.default_pose.shape != (self.policy.act_dim,) or self.slices["joint_pos"].size != self.policy.act_dim:
      raise PolicyFileError(f"{where}: default_pose has {self.default_pose.size} entries and the observation "
                            f"{self.slices['joint_pos'].size} joint_pos entries for {self.policy.act_dim} actions")
    self.scale = np.float32(c["action_scale"])
    ranges = [a.get("ctrlrange") for a in c.get("actuators") or []]
    if len(ranges) == self.policy.act_dim and all(r is not None for r in ranges):
      self.lo, self.hi = (np.asarray([r[k] for r in ranges], np.float32) for k in (0, 1))
    else:
      self.lo = self.hi = None
    trained = (m.get("env_settings") or {}).get("fixed_command")
    self.trained_command = None if trained is None else np.asarray(trained, np.float32)
    self.allow_other_command = bool(allow_other_command)
    if noise_rng is not None and not isinstance(noise_rng, np.random.Generator):
      raise TypeError(f"noise_rng must be a numpy Generator (np.random.default_rng(seed)), not "
                      f"{type(noise_rng).__name__}")
    self.noise_rng = noise_rng
    self.dt = c.get("dt")
    self.set_command(self.trained_command if command is None else command)
    self.reset()

  def set_command(self, command) -> None:
    """The velocity command of the next observations (see the class docstring)."""
    if command is None:
      raise ValueError("the file records no command of its data (`env_settings.fixed_command`; export with the "
                       "dataset at hand, `doi export --data`): give `command=`")
    cmd = np.asarray(command, np.float32)
    if cmd.shape != self.slices["command"].shape or not np.all(np.isfinite(cmd)):
      raise ValueError(f"command must be {self.slices['command'].size} finite numbers, got {command!r}")
    if (self.trained_command is not None and not self.allow_other_command
        and not np.allclose(cmd, self.trained_command, atol=1e-6)):
      raise ValueError(f"command {cmd.tolist()}: the policies were trained on data with the command "
                       f"{self.trained_command.tolist()} only and do not follow another one; pass "
                       "allow_other_command=True to try")
    self.command = cmd

  def reset(self) -> None:
    self.last_action = np.zeros(self.policy.act_dim, np.float32)

  def observation(self, **readings) -> np.ndarray:
    unknown = sorted(set(readings) - set(self.READINGS))
    missing = [k for k in self.READINGS if k not in readings]
    if unknown or missing:
      raise TypeError(f"give exactly the readings {', '.join(self.READINGS)}"
                      + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                      + (f"; missing: {', '.join(missing)}" if missing else ""))
    values = {}
    for k in self.READINGS:
      v = np.asarray(readings[k], np.float32)
      size = self.slices[self._GROUP.get(k, k)].size
      if v.shape != (size,):
        raise ValueError(f"{k} has shape {v.shape}; expected ({size},)")
      if not np.all(np.isfinite(v)):
        raise ValueError(f"{k}{np.flatnonzero(~np.isfinite(v)).tolist()} is not finite")
      values[self._GROUP.get(k, k)] = v
    norm = float(np.linalg.norm(values["gravity"]))
    if not 0.9 < norm < 1.1:
      raise ValueError(f"gravity has norm {norm:.3g}: give the unit vector of gravity in the base frame, not m/s²")
    values["joint_pos"] = values["joint_pos"] - self.default_pose
    values["last_action"], values["command"] = self.last_action, self.command
    obs = np.zeros(self.policy.obs_dim, np.float32)
    for group, idx in self.slices.items():
      obs[idx] = values[group]
    return obs

  def __call__(self, **readings) -> np.ndarray:
    """The joint targets for these readings (and the policy's action, kept as the next observation's previous
    action)."""
    obs = self.observation(**readings)
    noise = None if self.noise_rng is None else self.noise_rng.standard_normal(self.policy.act_dim)
    action = self.policy(obs, noise=None if noise is None else noise.astype(np.float32))
    self.last_action = action.astype(np.float32)
    target = self.default_pose + self.scale * action
    return target if self.lo is None else np.clip(target, self.lo, self.hi)


def load(path: str | os.PathLike) -> PolicySet:
  """Reads a `doi export` file; PolicyFileError naming the file and the field for anything unusable."""
  path = Path(path)
  if not path.is_file():
    raise PolicyFileError(f"{path}: no such file (expected a policy file written by `doi export`)")
  try:
    with open(path, "rb") as f:
      head = f.read(4)
  except OSError as e:
    raise PolicyFileError(f"{path}: cannot be read ({type(e).__name__}: {e})") from None
  if head != b"PK\x03\x04":  # not a zip: np.load would call a text file "pickled (object) data"
    raise PolicyFileError(f"{path}: cannot be read as a policy file: not an .npz file (no zip archive); expected a "
                          "policy file written by `doi export`")
  try:
    with np.load(path, allow_pickle=False) as f:
      arrays = {k: np.asarray(f[k]) for k in f.files}
  except Exception as e:  # not a zip / truncated / pickled objects
    raise PolicyFileError(f"{path}: cannot be read as a policy file (not an .npz of plain arrays: "
                          f"{type(e).__name__}: {e})") from None

  def bad(what: str) -> PolicyFileError:
    return PolicyFileError(f"{path}: {what}")

  if "meta" not in arrays:
    raise bad("no `meta` entry: not a policy file written by `doi export`")
  try:
    meta = json.loads(str(arrays["meta"]))
  except ValueError as e:
    raise bad(f"`meta` is not JSON ({e})") from None
  if not isinstance(meta, dict) or meta.get("format") != FORMAT:
    raise bad(f"`meta.format` is {meta.get('format') if isinstance(meta, dict) else meta!r}, not {FORMAT!r}")
  if meta.get("format_version") != FORMAT_VERSION:
    raise bad(f"`meta.format_version` is {meta.get('format_version')!r}; this reader knows {FORMAT_VERSION} "
              f"(export the run again with this version of doi-jax)")
  try:
    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    out = meta["output"]
    mean_clamp, log_std_range = float(out["mean_clamp"]), tuple(float(v) for v in out["log_std_range"])
    entries = list(meta["policies"])
  except (KeyError, TypeError, ValueError) as e:
    raise bad(f"`meta` lacks or has a bad field ({type(e).__name__}: {e})") from None
  for k in ("obs_mean", "obs_std"):
    if k not in arrays:
      raise bad(f"missing array {k!r}")
    if arrays[k].shape != (obs_dim,) or not np.all(np.isfinite(arrays[k])):
      raise bad(f"array {k!r} has shape {arrays[k].shape} or non-finite values; expected finite [{obs_dim}]")
  if np.any(arrays["obs_std"] <= 0):
    raise bad("array 'obs_std' has entries <= 0")
  obs_mean, obs_std = arrays["obs_mean"].astype(np.float32), arrays["obs_std"].astype(np.float32)

  policies: dict[str, Policy] = {}
  for k, entry in enumerate(entries):
    name = entry.get("name") if isinstance(entry, dict) else None
    if not isinstance(name, str) or not name or name in policies:
      raise bad(f"`meta.policies[{k}].name` is {name!r}: missing or repeated")
    layers = []
    width = obs_dim
    for i in range(int(entry.get("num_layers", 0))):
      wk, bk = f"p{k}_w{i}", f"p{k}_b{i}"
      if wk not in arrays or bk not in arrays:
        raise bad(f"policy {name!r}: missing array {wk if wk not in arrays else bk!r}")
      w, b = arrays[wk].astype(np.float32), arrays[bk].astype(np.float32)
      if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
        raise bad(f"policy {name!r}: layer {i} has kernel {w.shape} and bias {b.shape}; expected [{width}, n], [n]")
      if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
        raise bad(f"policy {name!r}: layer {i} has non-finite weights")
      layers.append((w, b))
      width = w.shape[1]
    if not layers or width != 2 * act_dim:
      raise bad(f"policy {name!r}: {len(layers)} layers ending in {width} outputs; expected ≥ 1 layer ending in "
                f"2 × act_dim = {2 * act_dim}")
    policies[name] = Policy(name, layers, obs_mean, obs_std, act_dim, mean_clamp, log_std_range,
                            {k2: v for k2, v in entry.items() if k2 not in ("name", "num_layers")})
  if not policies:
    raise bad("`meta.policies` is empty")
  return PolicySet(path, meta, policies)


def describe(policies: PolicySet) -> str:
  """A few lines for people: the policies, the observation layout and the control mapping of a file."""
  m = policies.meta
  src = m.get("source") or {}
  lines = [f"{policies.path}: {len(policies)} policies of env {m.get('env')!r}, observation {m['obs_dim']} → "
           f"action {m['act_dim']} (from run {src.get('run')!r}, training step {src.get('outer_step')})",
           "policies: " + ", ".join(policies.names)]
  obs = m.get("observation") or {}
  if obs.get("names"):
    lines.append("observation: " + ", ".join(obs["names"]))
  if obs.get("description"):
    lines.append(f"  ({obs['description']})")
  ctrl = m.get("control")
  if ctrl:
    lines.append(f"control: every {ctrl.get('dt')} s; {ctrl.get('mapping')}")
    for a in ctrl.get("actuators") or []:
      lines.append("  " + ", ".join(f"{k} {v}" for k, v in a.items()))
  else:
    lines.append("control: not known for this env (map the action to your actuators as the env you trained on did)")
  if m.get("env_settings"):
    lines.append(f"env settings of the data: {json.dumps(m['env_settings'])}")
  check = m.get("check") or {}
  if check:
    lines.append(f"checked against the trained policies: largest action difference "
                 f"{check.get('max_abs_action_diff', float('nan')):.1e} on {check.get('rows')} "
                 f"{check.get('observations', '')} observations")
  for note in m.get("notes") or []:
    lines.append(f"note: {note}")
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if len(argv) != 1 or argv[0] in ("-h", "--help"):
    helped = argv[:1] in (["-h"], ["--help"])
    print("usage: python -m doi_jax.deploy FILE   (a policy file written by `doi export`)",
          file=sys.stdout if helped else sys.stderr)
    return 0 if helped else 2
  try:
    print(describe(load(argv[0])))
  except PolicyFileError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
