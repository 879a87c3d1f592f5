"""`doi export`: a trained run's policies as one NumPy file for a robot or another simulator.

    doi export --run RUN [--out FILE] [--policies NAME ...] [--data DIR] [--force]

writes FILE (default RUN/export/policies.npz): the SMODICE expert π_E ("expert") and every skill of every sweep
entry ("eps=1/skill=2", or "sigma=0.5/skill=2" for a fixed-σ sweep), or only the policies named by --policies,
with the observation statistics, the names of the observation entries, and for the envs of this project what the
action means on the robot (the control period, the action → actuator mapping, the actuators' gains and limits).
`doi_jax.deploy` reads the file with NumPy alone (no JAX): `deploy.load(FILE)["eps=1/skill=2"](obs) -> action`,
the same action as the trained policy (`doi_jax.load_run(RUN).policy_apply`) up to float32 rounding, which
`doi export` checks on the dataset's observations before it writes. An existing FILE is kept unless --force; the
file is written under a temporary name and renamed, so a FILE that exists is complete.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from doi_jax import deploy
from doi_jax.errors import UserError

PROG = "doi export"
CHECK_ROWS = 512
CHECK_TOL = 1e-4  # |Δaction| between the file's NumPy policy and the JAX policy, on actions in (-1, 1)


def policy_names(epsilons: np.ndarray, fixed_sigma: np.ndarray, num_skills: int) -> list[tuple[str, dict]]:
  """(name, entry) of every policy of a run: "expert" first, then each sweep entry's skills ("eps=1/skill=2",
  "sigma=0.5/skill=2"). Sweep entries whose labels coincide (the same ε twice) get their index: "eps=1#0", "eps=1#1"."""
  eps_all, fs_all = np.asarray(epsilons, np.float64), np.asarray(fixed_sigma, np.float64)
  labels = [f"sigma={fs:g}" if math.isfinite(fs) else f"eps={eps:g}" for eps, fs in zip(eps_all, fs_all)]
  labels = [f"{lab}#{e}" if labels.count(lab) > 1 else lab for e, lab in enumerate(labels)]
  out = [("expert", {"kind": "expert", "epsilon": None, "fixed_sigma": None, "skill": None, "sweep_index": None})]
  for e, (eps, fs) in enumerate(zip(eps_all, fs_all)):
    for z in range(int(num_skills)):
      out.append((f"{labels[e]}/skill={z}", {"kind": "skill", "epsilon": float(eps) if math.isfinite(eps) else None,
                                             "fixed_sigma": float(fs) if math.isfinite(fs) else None, "skill": z,
                                             "sweep_index": e}))
  return out


def resolve_names(names: Sequence[str], all_names: list[tuple[str, dict]]) -> list[tuple[str, dict]]:
  """The entries --policies names: exact names, or "eps=X/skill=Z" / "sigma=X/skill=Z" with X as any spelling of
  the number (eps=1.0 for eps=1). UserError for an unknown, ambiguous or repeated one."""
  by_name = dict(all_names)
  chosen, bad = [], []
  for n in names:
    if n in by_name:
      chosen.append((n, by_name[n]))
      continue
    hits = []
    key, _, rest = n.partition("=")
    value, _, skill = rest.partition("/skill=")
    try:
      v, z = float(value), int(skill)
    except ValueError:
      v = z = None
    if key in ("eps", "sigma") and v is not None:
      field = "epsilon" if key == "eps" else "fixed_sigma"
      hits = [(m, e) for m, e in all_names if e["kind"] == "skill" and e["skill"] == z and e[field] is not None
              and math.isclose(e[field], v, rel_tol=1e-6, abs_tol=1e-12)
              and (key == "sigma" or e["fixed_sigma"] is None)]
    if len(hits) == 1:
      chosen.append(hits[0])
    elif len(hits) > 1:
      raise UserError(f"--policies {n!r} matches {', '.join(m for m, _ in hits)}: give one of these names")
    else:
      bad.append(n)
  if bad:
    raise UserError(f"--policies: {', '.join(map(repr, bad))} not in this run; it has "
                    f"{', '.join(m for m, _ in all_names)}")
  seen = [m for m, _ in chosen]
  if len(set(seen)) != len(seen):
    raise UserError(f"--policies names a policy twice: {list(names)}")
  return chosen


def _layers(params: Any) -> list[tuple[np.ndarray, np.ndarray]]:
  """The Dense layers of a TanhGaussianPolicy's parameters ({"params": {"trunk": {"Dense_i": ...}}}), in order."""
  trunk = params["params"]["trunk"]
  names = sorted(trunk, key=lambda k: int(k.rsplit("_", 1)[1]))
  return [(np.asarray(trunk[k]["kernel"], np.float32), np.asarray(trunk[k]["bias"], np.float32)) for k in names]


def folded_layers(params: Any, obs_dim: int, num_skills: int, skill: int) -> list[tuple[np.ndarray, np.ndarray]]:
  """The policy of one skill as a plain MLP of the normalised observation: the trained network's first layer sees
  [obs, one-hot(skill)], so its kernel rows for the one-hot enter as a constant, added to the first bias."""
  layers = _layers(params)
  w0, b0 = layers[0]
  if w0.shape[0] != obs_dim + num_skills or not 0 <= skill < num_skills:
    raise UserError(f"policy's first layer takes {w0.shape[0]} inputs; expected {obs_dim} observations + "
                    f"{num_skills} skills (skill {skill})")
  layers[0] = (np.ascontiguousarray(w0[:obs_dim]), (b0 + w0[obs_dim + skill]).astype(np.float32))
  return layers


def control_of(env) -> dict | None:
  """The env's action → actuator mapping (its `control_mapping()`, None if it has none) and, from its MuJoCo model
  (`env.mj_model`), the actuators: name, joint, gear, control and force ranges, and a position actuator's PD gains."""
  mapping = getattr(env, "control_mapping", None)
  if mapping is None:
    return None
  out = dict(mapping())
  m = getattr(env, "mj_model", None)
  if m is not None:
    import mujoco
    acts = []
    for i in range(m.nu):
      a: dict[str, Any] = {"name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator_{i}"}
      if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT:
        a["joint"] = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[i, 0]))
      a["gear"] = round(float(m.actuator_gear[i, 0]), 6)
      if m.actuator_ctrllimited[i]:
        a["ctrlrange"] = [round(float(v), 6) for v in m.actuator_ctrlrange[i]]
      if m.actuator_forcelimited[i]:
        a["forcerange"] = [round(float(v), 6) for v in m.actuator_forcerange[i]]
      if m.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_biasprm[i, 1] != 0:
        # MuJoCo's <position>: force = kp·ctrl − kp·q − kv·q̇
        a["kp"] = round(float(m.actuator_gainprm[i, 0]), 6)
        a["kd"] = round(float(-m.actuator_biasprm[i, 2]), 6)
      acts.append(a)
    out["actuators"] = acts
  return out


def load_data(data: str | None, config: dict, trained) -> tuple[Any, Path | None, str | None]:
  """The run's D_O (for the env settings, the observation names and the check's rows): --data (a data folder, or a
  D4RL file / Minari folder as `doi train --data` takes them), else what RUN/config.json records, when it is still
  there. Returns (offline or None, the data folder or None, a note when the data was not found). UserError when
  --data is not the run's dataset (other fingerprint or observation size)."""
  from doi_jax import dataset
  given = data is not None
  src = data if given else config.get("data")
  if not src:
    return None, None, "the run records no dataset and --data was not given"
  path = Path(src)
  if not path.exists():
    if given:
      raise UserError(f"--data {data}: no such file or folder")
    return None, None, f"the run's dataset {src} is not there any more (pass --data)"
  folder = path if path.is_dir() and any((path / n).exists() for n in ("offline.hdf5", "offline")) else None
  try:
    offline = dataset.load_offline(folder / "offline.hdf5" if folder is not None else path)
  except UserError as e:
    if given:
      raise UserError(f"--data {data}: {e}") from None
    return None, None, f"the run's dataset {src} cannot be read ({e})"
  what = f"--data {data}" if given else f"the run's dataset {src}"
  if offline.obs_dim != trained.obs_dim:
    raise UserError(f"{what} has {offline.obs_dim} observation entries but the run's policies take "
                    f"{trained.obs_dim}: not the dataset this run was trained on")
  from doi_jax.evaluation.inputs import check_fingerprint
  check_fingerprint(offline, config, what)
  return offline, folder, None


def build(run: str | Path, names: Sequence[str] | None = None, data: str | None = None) -> tuple[dict, dict]:
  """The arrays and metadata of a run's policy file (not written): (arrays, meta). Checks every policy of the file
  against the trained JAX policy on the dataset's observations (random ones when the data is not at hand)."""
  import jax
  from doi_jax import train
  from doi_jax.doi import networks
  from doi_jax.evaluation.inputs import LOCOMOTION_ENV, check_run_dir, env_settings, read_config

  run = Path(run)
  if not run.is_dir():
    raise UserError(f"--run {str(run)!r}: no such folder (expected the --out folder of `doi train`)")
  check_run_dir(run)  # a run that has not finished training is refused, as by `doi eval`
  config = read_config(run)
  trained = train.load_run(run)
  all_names = policy_names(trained.epsilons, trained.fixed_sigma, trained.num_skills)
  chosen = resolve_names(names, all_names) if names else all_names

  offline, data_dir, missing = load_data(data, config, trained)
  notes = []
  if missing:
    notes.append(f"{missing}: the file records no env settings and the check ran on random observations")
  env_name = trained.env_name
  sim_name = LOCOMOTION_ENV.get(env_name, env_name)
  import envs
  known = env_name is not None and sim_name in envs.names()
  settings = env_settings(offline, data_dir, sim_name) if known and offline is not None else {}
  control = None
  if known:
    env = envs.make(sim_name, **settings)
    if env.observation_size != trained.obs_dim or env.action_size != trained.act_dim:
      raise UserError(f"{run}: policies take {trained.obs_dim} observations / give {trained.act_dim} actions but env "
                      f"{sim_name} has {env.observation_size} / {env.action_size}")
    control = control_of(env)
    obs_text = None if control is None else control.pop("observation", None)
    obs_names = envs.observation_names(sim_name)
  else:
    obs_names = (offline.attrs.get("obs_names") if offline is not None else None)
    if obs_names is not None and len(obs_names) != trained.obs_dim:
      obs_names = None
    obs_text = None
    notes.append(f"env {env_name!r} is not in this project's registry: no control mapping"
                 + ("" if obs_names is not None else " and no observation names"))
  if control is None and known:
    notes.append(f"env {sim_name!r} has no control_mapping(): the file does not say what the action drives")

  obs_mean = np.asarray(trained.obs_mean, np.float32)
  obs_std = np.asarray(trained.obs_std, np.float32)
  arrays: dict[str, np.ndarray] = {"obs_mean": obs_mean, "obs_std": obs_std}
  entries = []
  policy_params = trained.params["doi"].policy.params
  expert_params = trained.params["expert"].policy.params
  for k, (name, entry) in enumerate(chosen):
    if entry["kind"] == "expert":
      layers = folded_layers(expert_params, trained.obs_dim, 1, 0)
    else:
      params = jax.tree.map(lambda x, e=entry["sweep_index"]: np.asarray(x[e]), policy_params)
      layers = folded_layers(params, trained.obs_dim, trained.num_skills, entry["skill"])
    for i, (w, b) in enumerate(layers):
      arrays[f"p{k}_w{i}"], arrays[f"p{k}_b{i}"] = w, b
    entries.append({"name": name, **{k2: v for k2, v in entry.items() if k2 != "sweep_index"},
                    "num_layers": len(layers)})

  meta = {
      "format": deploy.FORMAT, "format_version": deploy.FORMAT_VERSION,
      "obs_dim": int(trained.obs_dim), "act_dim": int(trained.act_dim), "policies": entries,
      "output": {"hidden_activation": "relu", "mean_clamp": float(networks.MEAN_CLAMP),
                 "log_std_range": [float(networks.LOG_STD_MIN), float(networks.LOG_STD_MAX)],
                 "action": "tanh(clip(mean) + exp(clip(log_std)) · noise); noise = 0: the deterministic policy"},
      "observation": {"names": None if obs_names is None else [str(n) for n in obs_names], "description": obs_text,
                      "normalisation": "(obs - obs_mean) / obs_std"},
      "env": env_name, "env_settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in settings.items()},
      "control": control,
      "source": {"run": run.resolve().name, "outer_step": int(trained.outer_step),
                 "config_name": config.get("config_name"),
                 "dataset_fingerprint": (config.get("dataset") or {}).get("fingerprint")},
      "notes": notes,
  }
  if offline is not None:
    idx = np.unique(np.linspace(0, offline.num_rows - 1, min(CHECK_ROWS, offline.num_rows)).astype(np.int64))
    check_rows, source = np.asarray(offline.observations[idx], np.float32), "dataset"
  else:
    rng = np.random.default_rng(0)
    check_rows = (obs_mean + obs_std * rng.standard_normal((CHECK_ROWS, trained.obs_dim))).astype(np.float32)
    source = "random (obs_mean + obs_std · N(0, 1))"
  meta["check"] = {**check_against_jax(arrays, meta, trained, chosen, check_rows), "observations": source}
  return arrays, meta


def check_against_jax(arrays: dict, meta: dict, trained, chosen, obs: np.ndarray) -> dict:
  """The largest |action difference| between each policy of the file and the trained JAX policy on `obs`
  (deterministic, and sampled: the JAX policy with a key, the file's with the standard-normal draws that key gives,
  `networks.tanh_gaussian_sample`); UserError above CHECK_TOL."""
  import jax
  import jax.numpy as jnp
  key = jax.random.PRNGKey(1)
  noise = np.asarray(jax.random.normal(key, (obs.shape[0], trained.act_dim), jnp.float32))
  x = jnp.asarray(obs)
  worst = 0.0
  for k, (name, entry) in enumerate(chosen):
    layers = [(arrays[f"p{k}_w{i}"], arrays[f"p{k}_b{i}"]) for i in range(meta["policies"][k]["num_layers"])]
    p = deploy.Policy(name, layers, arrays["obs_mean"], arrays["obs_std"], trained.act_dim,
                      meta["output"]["mean_clamp"], meta["output"]["log_std_range"])
    if entry["kind"] == "expert":
      act = lambda k_=None: trained.expert_apply(x, k_)
    else:
      act = lambda k_=None, e=entry: trained.policy_apply(x, e["sweep_index"], e["skill"], k_)
    diff = max(float(np.max(np.abs(p(obs) - np.asarray(act())))),
               float(np.max(np.abs(p(obs, noise) - np.asarray(act(key))))))
    worst = max(worst, diff)
    if not diff <= CHECK_TOL:
      raise UserError(f"exported policy {name!r} differs from the trained one by {diff:.3g} (tolerance "
                      f"{CHECK_TOL:g}) on {obs.shape[0]} observations: nothing written; please report this")
  return {"rows": int(obs.shape[0]), "max_abs_action_diff": worst, "tolerance": CHECK_TOL}


def check_out(path: Path, force: bool) -> None:
  """UserError for an --out that cannot be written: not .npz, a folder, or an existing file without --force."""
  if path.suffix != ".npz":
    raise UserError(f"--out {path}: the file name must end in .npz")
  if path.is_dir():
    raise UserError(f"--out {path}: is a folder; give a file name (e.g. {path / 'policies.npz'})")
  if path.exists() and not force:
    raise UserError(f"--out {path}: exists; pass --force to replace it (or choose another --out)")


def write(path: Path, arrays: dict, meta: dict, force: bool = False) -> Path:
  """Writes the file under a temporary name next to `path`, then renames it onto `path`."""
  from doi_jax.fileio import atomic_path
  check_out(path, force)
  with atomic_path(path) as tmp:
    with open(tmp, "wb") as f:
      np.savez(f, meta=np.array(json.dumps(meta, ensure_ascii=False)), **arrays)
  return path


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog="Read the file with NumPy alone: from doi_jax import deploy; "
                                     "deploy.load(FILE)[NAME](obs). `python -m doi_jax.deploy FILE` describes it.")
  p.add_argument("--run", required=True, help="the --out folder of `doi train`")
  p.add_argument("--out", help="the file to write (.npz; default RUN/export/policies.npz)")
  p.add_argument("--policies", nargs="+", action="extend", metavar="NAME",
                 help='only these policies, e.g. expert "eps=1/skill=2" (default: all; names are listed by '
                      '`python -m doi_jax.deploy FILE` and in the error for an unknown one)')
  p.add_argument("--data", help="the run's dataset (a data folder, or the D4RL file / Minari folder `doi train "
                                "--data` was given), for the env settings, the observation names and the check's "
                                "observations (default: the one RUN/config.json records, if it is still there)")
  p.add_argument("--force", action="store_true", help="replace an existing --out file")
  return p


def main(argv: list[str] | None = None) -> int:
  args = parser().parse_args(sys.argv[1:] if argv is None else argv)
  out = Path(args.out) if args.out else Path(args.run) / "export" / "policies.npz"
  check_out(out, args.force)  # before loading the run: nothing would be written
  arrays, meta = build(args.run, args.policies, args.data)
  write(out, arrays, meta, force=args.force)
  check, n = meta["check"], len(meta["policies"])
  print(f"[doi export] {out}: {n} {'policy' if n == 1 else 'policies'} "
        f"({', '.join(p['name'] for p in meta['policies'])}); the NumPy policies match the trained ones to "
        f"{check['max_abs_action_diff']:.1e} on {check['rows']} {check['observations'].split(' ')[0]} observations",
        flush=True)
  for n in meta["notes"]:
    print(f"[doi export] note: {n}", flush=True)
  print(f"[doi export] use: python -m doi_jax.deploy {out}", flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
