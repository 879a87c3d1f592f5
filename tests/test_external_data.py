"""D4RL HDF5 files and Minari dataset folders as DOI data (doi_jax/external_data/): conversion row by row, bad
input refused naming file and key, `doi convert`, and a tiny `doi train` on each format.

The files are built by hand in the layouts those projects write: D4RL's flat keys (float32 arrays, bool
terminals/timeouts, infos/*, metadata/* with a string, a number and policy weights, no attributes) and Minari's
dataset folder (ROOT/data/main_data.hdf5 with episode_<i> groups and their id/total_steps/seed attributes,
ROOT/data/metadata.json with the serialised spaces and env_spec; Minari 0.4: the metadata as the HDF5 file's
attributes)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

import envs
from doi_jax import dataset, external_data
from doi_jax.cli import main as cli_main
from doi_jax.errors import UserError
from doi_jax.synthetic import ENV_NAME, write_synthetic

# The smallest `doi train` that runs every phase: tests/test_bad_input.py's (same shapes as its synthetic data, so
# one process compiles the trainer once for both files).
TINY = ["--num-skills", "2", "--batch-size", "16", "--outer-steps", "4", "--grad-steps", "2",
        "--classifier-steps", "5", "--expert-value-steps", "5", "--expert-policy-steps", "5",
        "--value-hidden", "8", "--policy-hidden", "8", "--disc-hidden", "8", "--classifier-hidden", "8",
        "--disdain-members", "2", "--checkpoint-every", "2", "--epsilon", "0", "1", "--no-progress"]


# ------------------------------------------------------------------ writers in the real layouts
def write_d4rl(path: Path, obs, actions, rewards, terminals, timeouts, next_obs=None, infos=None, attrs=None,
               drop=()) -> Path:
  """A D4RL HDF5 file as d4rl's generation scripts write it."""
  path.parent.mkdir(parents=True, exist_ok=True)
  with h5py.File(path, "w") as f:
    arrays = {"observations": np.asarray(obs, np.float32), "actions": np.asarray(actions, np.float32),
              "rewards": np.asarray(rewards, np.float32), "terminals": np.asarray(terminals),
              "timeouts": np.asarray(timeouts)}  # bool, as most D4RL files; some store 0/1 floats
    if next_obs is not None:
      arrays["next_observations"] = np.asarray(next_obs, np.float32)
    n = len(arrays["observations"])
    arrays["infos/action_log_probs"] = np.linspace(-1, 0, n).astype(np.float32)
    arrays["infos/qpos"] = np.arange(n * 3, dtype=np.float64).reshape(n, 3)
    for k, v in (infos or {}).items():
      arrays[f"infos/{k}"] = v
    for k, v in arrays.items():
      if k not in drop:
        f[k] = v
    f["metadata/algorithm"] = np.bytes_("SAC")
    f["metadata/iteration"] = np.int64(1000)
    f["metadata/policy/fc0/weight"] = np.zeros((4, 8), np.float32)
    for k, v in (attrs or {}).items():
      f.attrs[k] = v
  return path


def _space(kind: str, shape=None, subspaces=None, **kw) -> dict:
  if kind == "Box":
    return {"type": "Box", "dtype": "float32", "shape": list(shape), "low": (-np.ones(shape)).tolist(),
            "high": np.ones(shape).tolist()}
  if kind == "Dict":
    return {"type": "Dict", "subspaces": subspaces}
  return {"type": kind, **kw}


def write_minari(root: Path, episodes: list[dict], obs_space: dict, act_dim: int, env_id: str = "PointMass-v0",
                 version: str = "0.5", extra_meta=None) -> Path:
  """A Minari dataset folder (HDF5 storage). Each episode: observations [T+1, D] (or a dict of them), actions [T, A],
  rewards, terminations, truncations [T], optional infos dict. version "0.4": metadata as the file's attributes."""
  data = root / "data"
  data.mkdir(parents=True, exist_ok=True)
  total_steps = sum(len(e["actions"]) for e in episodes)
  meta = {"dataset_id": "toy/point/medium-v0", "total_episodes": len(episodes), "total_steps": total_steps,
          "data_format": "hdf5", "observation_space": json.dumps(obs_space),
          "action_space": json.dumps(_space("Box", (act_dim,))),
          "env_spec": json.dumps({"id": env_id, "entry_point": "toy:PointMass", "max_episode_steps": 50}),
          "minari_version": "0.5.1", "author": ["someone"], "algorithm_name": "random policy",
          **(extra_meta or {})}
  with h5py.File(data / "main_data.hdf5", "w", track_order=True) as f:
    for i, e in enumerate(episodes):
      g = f.create_group(f"episode_{i}")
      g.attrs["id"] = i
      g.attrs["total_steps"] = len(e["actions"])
      g.attrs["seed"] = 100 + i
      obs = e["observations"]
      if isinstance(obs, dict):
        for k, v in obs.items():
          g[f"observations/{k}"] = v
      else:
        g["observations"] = np.asarray(obs, np.float32)
      for k in ("actions", "rewards", "terminations", "truncations"):
        if k in e:
          g[k] = e[k]
      for k, v in (e.get("infos") or {}).items():
        g[f"infos/{k}"] = v
    if version == "0.4":
      for k, v in meta.items():
        if k != "data_format":
          f.attrs[k] = v if not isinstance(v, list) else json.dumps(v)
  if version != "0.4":
    (data / "metadata.json").write_text(json.dumps(meta))
  return root


def _episode(t: int, d: int = 3, a: int = 2, start: float = 0.0, end: str = "trunc", infos=None) -> dict:
  obs = start + np.arange((t + 1) * d, dtype=np.float32).reshape(t + 1, d)
  term, trunc = np.zeros(t, bool), np.zeros(t, bool)
  if end == "term":
    term[-1] = True
  elif end == "trunc":
    trunc[-1] = True
  return {"observations": obs, "actions": np.full((t, a), 0.5, np.float32) * np.sign(np.arange(t) % 2 - 0.5)[:, None],
          "rewards": np.arange(t, dtype=np.float64) + start, "terminations": term, "truncations": trunc,
          **({"infos": infos} if infos else {})}


# ------------------------------------------------------------------ D4RL: exact transitions
# 11 rows: episode 0 rows 0-3 (time-out at 3), 1 rows 4-6 (terminal at 6), 2 row 7 (a one-row time-out),
# 3 rows 8-10 (the file ends mid-episode).
N = 11
OBS = np.stack([np.arange(N), 100 + np.arange(N)], axis=1).astype(np.float32)
ACT = (np.tile(np.array([[0.5, -0.5]]), (N, 1)) * np.linspace(0.1, 1, N)[:, None]).astype(np.float32)
REW = np.arange(N, dtype=np.float32)
TERM = np.zeros(N, bool)
TERM[6] = True
TIMEOUT = np.zeros(N, bool)
TIMEOUT[[3, 7]] = True


def test_d4rl_without_next_observations_derives_them_and_drops_rows_without_successor(tmp_path, capsys):
  path = write_d4rl(tmp_path / "hopper-medium-v2.hdf5", OBS, ACT, REW, TERM, TIMEOUT)
  assert external_data.detect(path) == "d4rl"
  off = dataset.load_offline(path)
  kept = [0, 1, 2, 4, 5, 6, 8, 9]  # 3 and 10 have no successor; 7 is a whole one-row episode
  np.testing.assert_array_equal(off.observations, OBS[kept])
  np.testing.assert_array_equal(off.next_observations, OBS[[1, 2, 3, 5, 6, 6, 9, 10]])  # terminal row 6: s' = s
  np.testing.assert_array_equal(off.actions, ACT[kept])
  np.testing.assert_array_equal(off.rewards, REW[kept])
  np.testing.assert_array_equal(off.terminals, [0, 0, 0, 0, 0, 1, 0, 0])
  np.testing.assert_array_equal(off.timeouts, [0, 0, 1, 0, 0, 0, 0, 1])  # the new last rows of episodes 0 and 3
  np.testing.assert_array_equal(off.init_mask, [1, 0, 0, 1, 0, 0, 1, 0])
  np.testing.assert_array_equal(off.infos["episode"], [0, 0, 0, 1, 1, 1, 3, 3])
  np.testing.assert_array_equal(off.infos["timestep"], [0, 1, 2, 0, 1, 2, 0, 1])
  np.testing.assert_array_equal(off.infos["qpos"], np.arange(N * 3).reshape(N, 3)[kept])
  assert off.projection.tolist() == [0, 1] and off.attrs["dropped_rows"] == 3
  assert off.attrs["source_format"] == "d4rl"
  assert json.loads(off.attrs["source_metadata"]) == {"algorithm": "SAC", "iteration": 1000}
  err = capsys.readouterr().err
  assert "dropped 3 of 11 rows" in err and "the file's last row" in err and "Π(s) = all 2 observation columns" in err


def test_d4rl_with_next_observations_keeps_every_row(tmp_path):
  nxt = OBS + 0.5
  path = write_d4rl(tmp_path / "d.hdf5", OBS, ACT, REW, TERM.astype(np.float32), TIMEOUT, next_obs=nxt)  # 0/1 floats
  off = dataset.load_offline(path)
  np.testing.assert_array_equal(off.observations, OBS)
  np.testing.assert_array_equal(off.next_observations, nxt)
  np.testing.assert_array_equal(off.terminals, TERM)
  np.testing.assert_array_equal(off.timeouts, TIMEOUT)
  np.testing.assert_array_equal(off.init_mask, [1, 0, 0, 0, 1, 0, 0, 1, 1, 0, 0])
  np.testing.assert_array_equal(off.infos["episode"], [0, 0, 0, 0, 1, 1, 1, 2, 3, 3, 3])
  assert "dropped_rows" not in off.attrs


def test_d4rl_expert_file_gives_its_observations(tmp_path):
  off = dataset.load_offline(write_d4rl(tmp_path / "o.hdf5", OBS, ACT, REW, TERM, TIMEOUT))
  ex = dataset.load_expert(write_d4rl(tmp_path / "e.hdf5", OBS * 2, ACT, REW, TERM, TIMEOUT), off)
  np.testing.assert_array_equal(ex.observations, OBS * 2)  # states only: every row


@pytest.mark.parametrize("case, needles", [
    ("missing", ["missing key 'timeouts'"]),
    ("ragged", ["ragged lengths", "'actions' has 10 rows, 'observations' has 11"]),
    ("nan", ["'observations' has non-finite values", "(2, 1)"]),
    ("range", ["'actions' must lie in [-1, 1]", "max |a| = 3"]),
    ("flags", ["'terminals' must be boolean"]),
    ("next_dim", ["'next_observations' has 1 columns, 'observations' has 2"]),
])
def test_d4rl_bad_input_names_file_and_key(tmp_path, case, needles):
  obs, act, term, nxt, drop = OBS.copy(), ACT.copy(), TERM.astype(np.float32), None, ()
  if case == "missing":
    drop = ("timeouts",)
  elif case == "ragged":
    act = act[:-1]
  elif case == "nan":
    obs[2, 1] = np.nan
  elif case == "range":
    act[4, 0] = 3.0
  elif case == "flags":
    term[2] = 0.5
  elif case == "next_dim":
    nxt = OBS[:, :1]
  path = write_d4rl(tmp_path / "bad.hdf5", obs, act, REW, term, TIMEOUT, next_obs=nxt, drop=drop)
  with pytest.raises(UserError) as e:
    dataset.load_offline(path)
  for n in [str(path), *needles]:
    assert n in str(e.value), (n, str(e.value))


# ------------------------------------------------------------------ Minari: exact transitions
def test_minari_folder_converts_to_transitions(tmp_path, capsys):
  eps = [_episode(3, end="trunc", infos={"success": np.array([0, 0, 1, 1], bool),
                                          "qpos": np.arange(8, dtype=np.float64).reshape(4, 2)}),
         _episode(0, start=500.0, end="none", infos={"success": np.zeros(1, bool), "qpos": np.zeros((1, 2))}),
         _episode(2, start=1000.0, end="term", infos={"success": np.zeros(3, bool), "qpos": np.ones((3, 2))}),
         _episode(2, start=2000.0, end="none", infos={"success": np.zeros(3, bool), "qpos": np.ones((3, 2))})]
  root = write_minari(tmp_path / "toy-medium-v0", eps, _space("Box", (3,)), act_dim=2)
  assert external_data.detect(root) == "minari"
  off = dataset.load_offline(root)
  obs = np.concatenate([e["observations"][:-1] for e in eps])
  nxt = np.concatenate([e["observations"][1:] for e in eps])
  np.testing.assert_array_equal(off.observations, obs)
  np.testing.assert_array_equal(off.next_observations, nxt)
  np.testing.assert_array_equal(off.actions, np.concatenate([e["actions"] for e in eps]))
  np.testing.assert_array_equal(off.rewards, np.concatenate([e["rewards"] for e in eps]).astype(np.float32))
  np.testing.assert_array_equal(off.terminals, [0, 0, 0, 0, 1, 0, 0])
  np.testing.assert_array_equal(off.timeouts, [0, 0, 1, 0, 0, 0, 1])  # the last episode stopped mid-way: a time-out
  np.testing.assert_array_equal(off.init_mask, [1, 0, 0, 1, 0, 1, 0])
  np.testing.assert_array_equal(off.infos["episode"], [0, 0, 0, 2, 2, 3, 3])  # episode_1 has 0 steps
  np.testing.assert_array_equal(off.infos["timestep"], [0, 1, 2, 0, 1, 0, 1])
  np.testing.assert_array_equal(off.infos["success"], [0, 0, 1, 0, 0, 0, 0])  # T+1 infos: the row's s_t
  assert off.infos["qpos"].shape == (7, 2)
  assert off.env_name == "PointMass-v0" and off.attrs["source_format"] == "minari"
  assert json.loads(off.attrs["source_metadata"])["dataset_id"] == "toy/point/medium-v0"
  assert "skipped 1 empty episode" in capsys.readouterr().err
  # Its data/ folder and its main_data.hdf5 are the same dataset; so is Minari 0.4's layout (metadata as attributes).
  for p in (root / "data", root / "data" / "main_data.hdf5"):
    np.testing.assert_array_equal(dataset.load_offline(p).next_observations, nxt)
  old = write_minari(tmp_path / "v04", eps, _space("Box", (3,)), act_dim=2, version="0.4")
  assert not (old / "data" / "metadata.json").exists()
  o4 = dataset.load_offline(old)
  np.testing.assert_array_equal(o4.observations, obs)
  assert o4.env_name == "PointMass-v0"


def test_minari_dict_observations_are_flattened_in_the_space_order(tmp_path):
  def ep(t, s):
    return {"observations": {"observation": s + np.arange((t + 1) * 4, dtype=np.float32).reshape(t + 1, 4),
                             "achieved_goal": -s - np.arange((t + 1) * 2, dtype=np.float32).reshape(t + 1, 2),
                             "desired_goal": np.full((t + 1, 2), s, np.float32)},
            **{k: v for k, v in _episode(t).items() if k != "observations"}}
  space = _space("Dict", subspaces={"achieved_goal": _space("Box", (2,)), "desired_goal": _space("Box", (2,)),
                                    "observation": _space("Box", (4,))})
  eps = [ep(3, 0.0), ep(2, 10.0)]
  off = dataset.load_offline(write_minari(tmp_path / "goal", eps, space, act_dim=2))
  flat = [np.concatenate([e["observations"][k] for k in ("achieved_goal", "desired_goal", "observation")], 1)
          for e in eps]
  np.testing.assert_array_equal(off.observations, np.concatenate([f[:-1] for f in flat]))
  np.testing.assert_array_equal(off.next_observations, np.concatenate([f[1:] for f in flat]))
  assert off.attrs["obs_names"][:3] == ["achieved_goal[0]", "achieved_goal[1]", "desired_goal[0]"]
  assert off.attrs["obs_names"][-1] == "observation[3]"


@pytest.mark.parametrize("case, needles", [
    ("discrete_key", ["observation key 'mode' is a Discrete space: unsupported"]),
    ("int_leaf", ["'episode_0/observations/mode' has dtype int64, expected floating point"]),
    ("missing", ["missing key 'episode_1/truncations'"]),
    ("obs_rows", ["'episode_1/observations' has 3 rows, expected 4"]),
    ("ragged", ["ragged lengths: 'episode_0/rewards' has 2 rows, 'episode_0/actions' has 3"]),
    ("nan", ["'episode_1/observations' has non-finite values"]),
    ("range", ["'actions' must lie in [-1, 1]"]),
    ("early_end", ["'episode_0/terminations' is true at step 0 of 3"]),
    ("arrow", ["data_format 'arrow' is not supported"]),
    ("discrete_actions", ["action space 'Discrete' is unsupported"]),
    ("total", ["total_episodes is 5 but", "holds 2 episode groups"]),
])
def test_minari_bad_input_names_file_and_key(tmp_path, case, needles):
  eps = [_episode(3), _episode(3, start=50.0)]
  space, meta = _space("Box", (3,)), {}
  if case in ("discrete_key", "int_leaf"):
    for e in eps:
      e["observations"] = {"pos": e["observations"], "mode": np.zeros(4, np.int64)}
    space = _space("Dict", subspaces={"mode": _space("Discrete", n=3, start=0), "pos": _space("Box", (3,))})
    if case == "int_leaf":
      space = None
  elif case == "missing":
    del eps[1]["truncations"]
  elif case == "obs_rows":
    eps[1]["observations"] = eps[1]["observations"][:-1]
  elif case == "ragged":
    eps[0]["rewards"] = eps[0]["rewards"][:-1]
  elif case == "nan":
    eps[1]["observations"][1, 2] = np.nan
  elif case == "range":
    eps[1]["actions"][0, 1] = -2.0
  elif case == "early_end":
    eps[0]["terminations"][0] = True
  elif case == "arrow":
    meta = {"data_format": "arrow"}
  elif case == "discrete_actions":
    meta = {"action_space": json.dumps(_space("Discrete", n=4, start=0))}
  elif case == "total":
    meta = {"total_episodes": 5}
  root = write_minari(tmp_path / "bad", eps, space or _space("Box", (3,)), act_dim=2, extra_meta=meta)
  if space is None:  # no space in the metadata: the storage's structure decides
    m = json.loads((root / "data" / "metadata.json").read_text())
    del m["observation_space"]
    (root / "data" / "metadata.json").write_text(json.dumps(m))
  if case == "arrow":
    (root / "data" / "main_data.hdf5").unlink()
  with pytest.raises(UserError) as e:
    dataset.load_offline(root)
  msg = str(e.value)
  assert str(root) in msg, msg
  for n in needles:
    assert n in msg, (n, msg)


def test_a_folder_that_is_neither_format_is_refused(tmp_path):
  (tmp_path / "stuff").mkdir()
  with pytest.raises(UserError, match="is a folder, not an HDF5 file, nor a Minari dataset folder"):
    dataset.load_offline(tmp_path / "stuff")


# ------------------------------------------------------------------ projection
def test_projection_from_the_env_registry_else_identity(tmp_path, monkeypatch, capsys):
  path = write_d4rl(tmp_path / "d.hdf5", OBS, ACT, REW, TERM, TIMEOUT, attrs={"env": "toy_env"})
  monkeypatch.setattr(envs, "projection", lambda name: [1] if name == "toy_env" else None, raising=False)
  assert dataset.load_offline(path).projection.tolist() == [1]
  assert "columns [1] (env 'toy_env' in the env registry)" in capsys.readouterr().err

  def unknown(name):
    raise UserError(f"unknown env {name!r}")
  monkeypatch.setattr(envs, "projection", unknown, raising=False)
  assert dataset.load_offline(path).projection.tolist() == [0, 1]
  assert "env 'toy_env' has no projection in the env registry: Π(s) = all 2" in capsys.readouterr().err
  # The file's own attribute wins over the registry.
  path2 = write_d4rl(tmp_path / "d2.hdf5", OBS, ACT, REW, TERM, TIMEOUT, attrs={"env": "toy_env", "projection": [0]})
  monkeypatch.setattr(envs, "projection", lambda name: [1], raising=False)
  assert dataset.load_offline(path2).projection.tolist() == [0]


def test_disc_projection_from_the_env_registry(tmp_path, monkeypatch, capsys):
  """The discriminator's columns of a known env come along as the `disc_projection` attribute (`doi train`'s default
  for --disc-projection); the file's own attribute wins; an env without one leaves the discriminator on Π(s)."""
  from doi_jax.train import disc_projection_of
  path = write_d4rl(tmp_path / "d.hdf5", OBS, ACT, REW, TERM, TIMEOUT, attrs={"env": "toy_env"})
  monkeypatch.setattr(envs, "projection", lambda name: [0, 1], raising=False)
  monkeypatch.setattr(envs, "disc_projection", lambda name: [1] if name == "toy_env" else None, raising=False)
  off = dataset.load_offline(path)
  assert off.projection.tolist() == [0, 1] and disc_projection_of(off).tolist() == [1]
  assert "the discriminator sees columns [1] (env 'toy_env' in the env registry)" in capsys.readouterr().err
  path2 = write_d4rl(tmp_path / "d2.hdf5", OBS, ACT, REW, TERM, TIMEOUT,
                     attrs={"env": "toy_env", "disc_projection": [0]})
  assert disc_projection_of(dataset.load_offline(path2)).tolist() == [0]
  monkeypatch.setattr(envs, "disc_projection", lambda name: None, raising=False)
  assert disc_projection_of(dataset.load_offline(path)) is None
  # the real registry: a D4RL walker2d file named by --env gets Π(s) = all 17 columns and the torso's three
  monkeypatch.undo()
  obs17 = np.random.default_rng(0).normal(size=(N, 17)).astype(np.float32)
  path3 = write_d4rl(tmp_path / "w.hdf5", obs17, np.zeros((N, 6), np.float32), REW, TERM, TIMEOUT)
  src = external_data.read_source(path3, env="walker2d")
  assert src.attrs["projection"] == list(range(17)) and src.attrs["disc_projection"] == [8, 0, 1]


# ------------------------------------------------------------------ data folders and single sources
def test_data_folder_of_symlinks_single_sources_and_expert_share(tmp_path):
  src = write_d4rl(tmp_path / "src" / "hopper-medium-v2.hdf5", OBS, ACT, REW, TERM, TIMEOUT)
  exp = write_d4rl(tmp_path / "src" / "hopper-expert-v2.hdf5", OBS + 1, ACT, REW, TERM, TIMEOUT)
  data = tmp_path / "data"
  data.mkdir()
  (data / "offline.hdf5").symlink_to(src)
  (data / "expert.hdf5").symlink_to(exp)
  off, ex = dataset.load_pair(data)
  assert off.num_rows == 8 and ex.observations.shape == (N, 2)

  with pytest.raises(UserError) as e:  # one file: where is D_E?
    dataset.load_pair(src)
  assert "is a D4RL HDF5 file" in str(e.value) and "doi convert" in str(e.value) and "DIR/expert.hdf5" in str(e.value)
  off2, ex2 = dataset.load_pair(src, expert=exp)
  np.testing.assert_array_equal(ex2.observations, OBS + 1)

  # The top-return quarter of the 3 episodes with rows: ceil(0.25 * 3) = 1 episode, the last (rewards 8 + 9).
  off3, ex3 = dataset.load_pair(src, expert_share=0.25)
  np.testing.assert_array_equal(ex3.observations, OBS[[8, 9]])
  np.testing.assert_array_equal(off3.infos["is_expert"], [0, 0, 0, 0, 0, 0, 1, 1])
  with pytest.raises(UserError, match="must be a fraction"):
    dataset.load_pair(src, expert_share=1.5)

  # Minari folders sit at DIR/offline/ and DIR/expert/ (or behind offline.hdf5 / expert.hdf5 symlinks).
  mdata = tmp_path / "mdata"
  write_minari(mdata / "offline", [_episode(3), _episode(4, start=9.0)], _space("Box", (3,)), act_dim=2)
  write_minari(mdata / "expert", [_episode(5, start=-3.0)], _space("Box", (3,)), act_dim=2)
  moff, mex = dataset.load_pair(mdata)
  assert moff.num_rows == 7
  np.testing.assert_array_equal(mex.observations, _episode(5, start=-3.0)["observations"][:-1])


# ------------------------------------------------------------------ doi convert
def test_doi_convert_writes_native_files_and_never_overwrites_without_force(tmp_path, capsys):
  src = write_d4rl(tmp_path / "d.hdf5", OBS, ACT, REW, TERM, TIMEOUT)
  exp = write_d4rl(tmp_path / "e.hdf5", OBS + 1, ACT, REW, TERM, TIMEOUT)
  out = tmp_path / "out"
  assert cli_main(["convert", "--from", "d4rl", str(src), "--expert", str(exp), "--out", str(out),
                   "--projection", "1"]) == 0
  assert "wrote" in capsys.readouterr().out
  assert external_data.detect(out / "offline.hdf5") == "native"
  off, ex = dataset.load_pair(out)
  ref = dataset.load_offline(src)
  for k in ("observations", "actions", "next_observations", "terminals", "timeouts", "rewards"):
    np.testing.assert_array_equal(getattr(off, k), getattr(ref, k))
  np.testing.assert_array_equal(off.infos["episode"], ref.infos["episode"])
  assert off.projection.tolist() == [1] and off.attrs["source_format"] == "d4rl"
  np.testing.assert_array_equal(ex.observations, OBS + 1)
  assert sorted(p.name for p in out.iterdir()) == ["expert.hdf5", "offline.hdf5"]  # no temporary left behind

  before = {p.name: p.read_bytes() for p in out.iterdir()}
  capsys.readouterr()
  assert cli_main(["convert", str(src), "--expert", str(exp), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert "exists: pass --force" in err and "\n" not in err.strip()
  assert {p.name: p.read_bytes() for p in out.iterdir()} == before
  assert cli_main(["convert", str(src), "--expert-share", "0.5", "--out", str(out), "--force"]) == 0
  off, ex = dataset.load_pair(out)
  assert off.projection.tolist() == [0, 1] and off.infos["is_expert"].sum() == ex.observations.shape[0] == 5

  text = tmp_path / "notes.hdf5"
  text.write_text("not HDF5")
  for argv, needle in (
      (["--from", "minari", str(src), "--expert", str(exp)], "is a d4rl dataset"),
      ([str(src)], "give the expert states D_E"),
      ([str(src), "--expert", str(exp), "--projection", "0,7"], "--projection '0,7': indices out of range"),
      ([str(src), "--expert", str(exp), "--projection", "a"], "expected comma-separated integer"),
      ([str(tmp_path / "nope.hdf5"), "--expert", str(exp)], "does not exist"),
      ([str(out / "offline.hdf5"), "--expert", str(exp)], "already in this project's format"),
      ([str(text)], "is not an HDF5 file: give a D4RL .hdf5 file or a Minari dataset folder")):
    capsys.readouterr()
    assert cli_main(["convert", *argv, "--out", str(tmp_path / "other")]) == 2
    assert needle in capsys.readouterr().err, (argv, needle)
  assert not (tmp_path / "other").exists()


def test_doi_convert_of_a_minari_folder(tmp_path):
  root = write_minari(tmp_path / "m", [_episode(3), _episode(4, start=9.0, end="term")], _space("Box", (3,)), 2)
  expert = write_minari(tmp_path / "mx", [_episode(5, start=-3.0)], _space("Box", (3,)), 2)
  assert cli_main(["convert", "--from", "minari", str(root), "--expert", str(expert), "--out",
                   str(tmp_path / "out")]) == 0
  off, ex = dataset.load_pair(tmp_path / "out")
  ref = dataset.load_offline(root)
  np.testing.assert_array_equal(off.next_observations, ref.next_observations)
  assert off.env_name == "PointMass-v0" and ex.observations.shape == (5, 3)


# ------------------------------------------------------------------ a tiny `doi train` on each format
def _as_d4rl(native: Path, out: Path) -> Path:
  """The synthetic pair as D4RL files: flat keys with next_observations, no format_version; Π(s) as an attribute."""
  off = dataset.load_offline(native / "offline.hdf5")
  ex = dataset.load_expert(native / "expert.hdf5", off)
  src = out / "src"
  write_d4rl(src / "point-mixed-v2.hdf5", off.observations, off.actions, off.rewards, off.terminals, off.timeouts,
             next_obs=off.next_observations, attrs={"projection": np.array([2, 3])})
  m = ex.observations.shape[0]
  write_d4rl(src / "point-expert-v2.hdf5", ex.observations, np.zeros((m, 2)), np.zeros(m), np.zeros(m), np.zeros(m))
  data = out / "data"
  data.mkdir()
  (data / "offline.hdf5").symlink_to(src / "point-mixed-v2.hdf5")
  (data / "expert.hdf5").symlink_to(src / "point-expert-v2.hdf5")
  return data


def _as_minari(native: Path, out: Path) -> Path:
  """The synthetic pair as two Minari folders (its env named in env_spec: Π(s) from the env registry)."""
  off = dataset.load_offline(native / "offline.hdf5")
  ex = dataset.load_expert(native / "expert.hdf5", off)
  starts = np.flatnonzero(off.init_mask).tolist() + [off.num_rows]
  eps = []
  for a, b in zip(starts[:-1], starts[1:]):
    eps.append({"observations": np.concatenate([off.observations[a:b], off.next_observations[b - 1:b]]),
                "actions": off.actions[a:b], "rewards": off.rewards[a:b].astype(np.float64),
                "terminations": off.terminals[a:b], "truncations": off.timeouts[a:b]})
  data = out / "data"
  write_minari(data / "offline", eps, _space("Box", (4,)), act_dim=2, env_id=ENV_NAME)
  m = ex.observations.shape[0]
  write_minari(data / "expert", [{"observations": np.concatenate([ex.observations, ex.observations[-1:]]),
                                  "actions": np.zeros((m, 2), np.float32), "rewards": np.zeros(m),
                                  "terminations": np.zeros(m, bool), "truncations": np.eye(1, m, m - 1)[0] > 0}],
               _space("Box", (4,)), act_dim=2, env_id=ENV_NAME)
  return data


def test_tiny_doi_train_on_d4rl_and_minari_matches_the_native_run(tmp_path, monkeypatch):
  """Both conversions of the synthetic pair reproduce its arrays, so the same seed trains the same ratios."""
  native = write_synthetic(tmp_path / "native", n_episodes=10, episode_length=30, seed=0)
  monkeypatch.setattr(envs, "projection", lambda name: [2, 3] if name == ENV_NAME else None, raising=False)
  folders = {"native": native, "d4rl": _as_d4rl(native, tmp_path / "d4rl"),
             "minari": _as_minari(native, tmp_path / "minari")}
  ref_off, ref_ex = dataset.load_pair(native)
  eta = {}
  for name, data in folders.items():
    off, ex = dataset.load_pair(data)
    for k in ("observations", "actions", "next_observations", "terminals", "timeouts", "init_mask", "projection"):
      np.testing.assert_array_equal(getattr(off, k), getattr(ref_off, k), err_msg=f"{name}: {k}")
    np.testing.assert_array_equal(ex.observations, ref_ex.observations, err_msg=name)
    run = tmp_path / f"run_{name}"
    assert cli_main(["train", "--data", str(data), "--out", str(run), *TINY]) == 0
    eta[name] = np.load(run / "ratios.npz")["eta"]
  # one D4RL file as --data, D_E from --expert: the same run
  single = tmp_path / "run_single"
  assert cli_main(["train", "--data", str(folders["d4rl"] / "offline.hdf5"), "--expert",
                   str(folders["d4rl"] / "expert.hdf5"), "--out", str(single), *TINY]) == 0
  eta["single"] = np.load(single / "ratios.npz")["eta"]
  for name in ("d4rl", "minari", "single"):
    np.testing.assert_allclose(eta[name], eta["native"], rtol=1e-6, err_msg=name)


def test_doi_train_refuses_bad_d4rl_data_in_one_line(tmp_path, capsys):
  data = tmp_path / "data"
  act = ACT.copy()
  act[2, 1] = 1.5
  write_d4rl(data / "offline.hdf5", OBS, act, REW, TERM, TIMEOUT)
  write_d4rl(data / "expert.hdf5", OBS, ACT, REW, TERM, TIMEOUT)
  capsys.readouterr()
  assert cli_main(["train", "--data", str(data), "--out", str(tmp_path / "run"), *TINY]) == 2
  err = capsys.readouterr().err.strip().splitlines()[-1]
  assert "offline.hdf5: 'actions' must lie in [-1, 1]" in err and "Traceback" not in err
  assert not (tmp_path / "run").exists()
  capsys.readouterr()
  assert cli_main(["train", "--data", str(data / "offline.hdf5"), "--out", str(tmp_path / "run"), *TINY]) == 2
  assert "is a D4RL HDF5 file, not a data folder" in capsys.readouterr().err
