"""The dataset contract: every violation is refused with a message naming file, key and problem."""

import h5py
import numpy as np
import pytest

from doi_jax import dataset
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("synth"), n_episodes=10, episode_length=20, seed=1)


def _arrays(n=30, d=4, a=2, seed=0):
  rng = np.random.default_rng(seed)
  timeouts = np.zeros(n, bool)
  timeouts[9::10] = True
  return {"observations": rng.normal(size=(n, d)).astype(np.float32),
          "actions": rng.uniform(-1, 1, size=(n, a)).astype(np.float32),
          "next_observations": rng.normal(size=(n, d)).astype(np.float32),
          "terminals": np.zeros(n, bool), "timeouts": timeouts,
          "infos/skill": np.arange(n) % 3}


def test_roundtrip_and_episode_starts(tmp_path):
  arrays = _arrays()
  arrays["terminals"][4] = True
  dataset.write_dataset(tmp_path / "o.hdf5", arrays, {"env": "toy", "projection": [0, 2]})
  d = dataset.load_offline(tmp_path / "o.hdf5")
  np.testing.assert_array_equal(d.observations, arrays["observations"])
  np.testing.assert_array_equal(d.projection, [0, 2])
  assert d.env_name == "toy" and d.attrs["format_version"] == dataset.FORMAT_VERSION
  expected = np.zeros(30, bool)
  expected[[0, 5, 10, 20]] = True
  np.testing.assert_array_equal(d.init_mask, expected)
  np.testing.assert_array_equal(d.infos["skill"], np.arange(30) % 3)


def test_projection_absent_is_identity(tmp_path):
  dataset.write_dataset(tmp_path / "o.hdf5", _arrays())
  assert dataset.load_offline(tmp_path / "o.hdf5").projection.tolist() == [0, 1, 2, 3]


def test_disc_projection_attribute(tmp_path):
  """`disc_projection`: the columns the discriminator sees, validated as `projection` is, and what `doi train`
  gives the discriminator unless --disc-projection says otherwise."""
  from doi_jax.train import disc_projection_of, with_disc_projection
  dataset.write_dataset(tmp_path / "o.hdf5", _arrays(), {"projection": [0, 1, 2, 3], "disc_projection": [3, 1]})
  d = dataset.load_offline(tmp_path / "o.hdf5")
  assert d.projection.tolist() == [0, 1, 2, 3] and disc_projection_of(d).tolist() == [3, 1]
  assert disc_projection_of(with_disc_projection(d, "2")).tolist() == [2]  # the option wins
  dataset.write_dataset(tmp_path / "plain.hdf5", _arrays())
  assert disc_projection_of(dataset.load_offline(tmp_path / "plain.hdf5")) is None  # Π(s)'s columns
  for bad, message in (([1, 7], "attribute 'disc_projection' has indices out of range: [1, 7] (observations have 4"),
                       ([2, 2], "attribute 'disc_projection' repeats indices: [2, 2]"),
                       (np.array([0.5]), "attribute 'disc_projection' must be a non-empty list of integer")):
    dataset.write_dataset(tmp_path / "bad.hdf5", _arrays(), {"disc_projection": bad})
    with pytest.raises(UserError) as e:
      dataset.load_offline(tmp_path / "bad.hdf5")
    assert message in str(e.value) and str(tmp_path / "bad.hdf5") in str(e.value)
  # an expert file that names other discriminator columns than D_O's is refused; the same ones (or none) pass
  for cols, ok in (([3, 1], True), ([0], False)):
    dataset.write_dataset(tmp_path / "e.hdf5", {"observations": np.zeros((5, 4), np.float32)},
                          {"disc_projection": cols})
    if ok:
      dataset.load_expert(tmp_path / "e.hdf5", d)
    else:
      with pytest.raises(UserError, match=r"e.hdf5: attribute 'disc_projection' \[0\] does not match the offline "
                                          r"dataset's \[3, 1\]"):
        dataset.load_expert(tmp_path / "e.hdf5", d)
  dataset.write_dataset(tmp_path / "e.hdf5", {"observations": np.zeros((5, 4), np.float32)})
  dataset.load_expert(tmp_path / "e.hdf5", d)


def test_synthetic_pair_loads(synth):
  off, exp = dataset.load_pair(synth)
  assert off.obs_dim == 4 and off.act_dim == 2 and exp.observations.shape[1] == 4
  assert off.infos["is_expert"].any() and not off.infos["is_expert"].all()
  assert off.projection.tolist() == [2, 3]


def _rewrite(src, dst, drop=(), replace=None, attrs=None):
  with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
    for k in ("observations", "actions", "next_observations", "terminals", "timeouts"):
      if k in f and k not in drop:
        g[k] = (replace or {}).get(k, f[k][()])
    for k, v in (replace or {}).items():
      if k not in g:
        g[k] = v
    for k, v in f.attrs.items():
      g.attrs[k] = v
    for k, v in (attrs or {}).items():
      g.attrs[k] = v


@pytest.mark.parametrize("case, message", [
    ("missing", "missing key 'actions'"),
    ("ragged", "ragged lengths"),
    ("rank", "'observations' has rank 3"),
    ("nonfinite", "non-finite"),
    ("empty", "empty"),
    ("proj_range", "out of range"),
    ("actions_range", "must lie in [-1, 1]"),
    ("next_dim", "'next_observations' has 3 columns"),
    ("bool", "must be boolean"),
])
def test_offline_violations(tmp_path, synth, case, message):
  src = synth / "offline.hdf5"
  bad = tmp_path / "bad.hdf5"
  with h5py.File(src, "r") as f:
    obs = f["observations"][()]
    n = obs.shape[0]
  kw = {}
  if case == "missing":
    kw = {"drop": ("actions",)}
  elif case == "ragged":
    kw = {"replace": {"terminals": np.zeros(n - 1, bool)}}
  elif case == "rank":
    kw = {"replace": {"observations": obs[:, :, None]}}
  elif case == "nonfinite":
    o = obs.copy()
    o[3, 1] = np.nan
    kw = {"replace": {"observations": o}}
  elif case == "empty":
    kw = {"replace": {k: np.zeros((0,) + s, np.float32) for k, s in
                      (("observations", (4,)), ("actions", (2,)), ("next_observations", (4,)))}
          | {"terminals": np.zeros(0, bool), "timeouts": np.zeros(0, bool)}}
  elif case == "proj_range":
    kw = {"attrs": {"projection": np.array([2, 9])}}
  elif case == "actions_range":
    kw = {"replace": {"actions": np.full((n, 2), 3.0, np.float32)}}
  elif case == "next_dim":
    kw = {"replace": {"next_observations": obs[:, :3]}}
  elif case == "bool":
    kw = {"replace": {"timeouts": np.full(n, 0.5)}}
  _rewrite(src, bad, **kw)
  with pytest.raises(UserError) as e:
    dataset.load_offline(bad)
  assert message in str(e.value) and str(bad) in str(e.value)


def test_expert_violations(tmp_path, synth):
  off = dataset.load_offline(synth / "offline.hdf5")
  dataset.write_dataset(tmp_path / "e.hdf5", {"observations": np.zeros((5, 3), np.float32)})
  with pytest.raises(UserError, match="obs_dim mismatch"):
    dataset.load_expert(tmp_path / "e.hdf5", off)
  dataset.write_dataset(tmp_path / "e2.hdf5", {"observations": np.zeros((5, 4), np.float32)},
                        {"projection": [0, 1]})
  with pytest.raises(UserError, match="does not match the offline"):
    dataset.load_expert(tmp_path / "e2.hdf5", off)
  with pytest.raises(UserError, match="does not exist"):
    dataset.load_expert(tmp_path / "nope.hdf5", off)
  (tmp_path / "junk.hdf5").write_text("not hdf5")
  with pytest.raises(UserError, match="not a readable HDF5"):
    dataset.load_expert(tmp_path / "junk.hdf5", off)


def test_writer_is_atomic_and_chunked(tmp_path):
  path = tmp_path / "o.hdf5"
  a = _arrays(n=30)
  with dataset.DatasetWriter(path, {"projection": [1]}) as w:
    for s in range(0, 30, 10):
      w.append({k: v[s:s + 10] for k, v in a.items()})
      assert not path.exists()  # nothing looks complete before close
  d = dataset.load_offline(path)
  np.testing.assert_array_equal(d.actions, a["actions"])

  path2 = tmp_path / "crash.hdf5"
  with pytest.raises(RuntimeError):
    with dataset.DatasetWriter(path2) as w:
      w.append({k: v[:10] for k, v in a.items()})
      raise RuntimeError("killed")
  assert list(tmp_path.glob("*crash*")) == []  # no file, no temporary left behind
