"""Inputs of the wrong type or meaning, from Python and in data files: each is refused with a UserError (IndexError
for `policy_apply`) that names the field, file or key before anything is written, accepted where the meaning is
plain (a NumPy scalar, one number for a list), or noted on stderr where the data may be meant as they are."""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path
from types import SimpleNamespace

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax import configs, dataset, fit
from doi_jax.doi.config import NAMED
from doi_jax.doi.inference import make_inference_fn, policy_network
from doi_jax.errors import UserError
from doi_jax.evaluation.summaries import offline_metrics
from doi_jax.synthetic import write_synthetic
from test_external_data import _episode, _space, write_d4rl, write_minari


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("syn"), n_episodes=4, episode_length=20, seed=0)


def _copy_with(src: Path, dst: Path, edit) -> Path:
  """A copy of the data folder `src` at `dst` whose offline.hdf5 `edit(f)` changed; returns dst/offline.hdf5."""
  shutil.copytree(src, dst)
  with h5py.File(dst / "offline.hdf5", "r+") as f:
    edit(f)
  return dst / "offline.hdf5"


def _set(f, key: str, value) -> None:
  del f[key]
  f[key] = value


# ------------------------------------------------------------------ 1. fit's keyword overrides
@pytest.mark.parametrize("overrides, message", [
    ({"outer_steps": 2.5}, "'outer_steps' is 2.5, not an integer"),
    ({"outer_steps": "3"}, "'outer_steps' is '3', not an integer"),
    ({"batch_size": 16.0}, "'batch_size' is 16.0, not an integer"),
    ({"gamma": "0.99"}, "'gamma' is '0.99', not a number"),
    ({"gamma": True}, "'gamma' is True, not a number"),
    ({"epsilon": "0,1"}, "'epsilon' is '0,1', not a list of numbers"),
    ({"epsilon": [0, True]}, "'epsilon' is [0, True], not a list of numbers (True is not a number)"),
    ({"value_hidden": [64, 2.0]}, "'value_hidden' is [64, 2.0], not a list of integers"),
    ({"variant": "dice"}, "'variant' is 'dice', not one of 'doi', 'smodice-dagger'"),
    ({"projection": np.array([True, False, True, False])}, "not a boolean mask; give the indices of the columns "
                                                           "(this mask's: 0,2)"),
    ({"projection": [0.0, 1.0]}, "--projection [0.0, 1.0]: expected observation column indices"),
    ({"expert_share": True}, "--expert-share True: must be a fraction in (0, 1] (a number, not a boolean)"),
])
def test_bad_overrides_are_refused_before_anything_is_written(data_dir, tmp_path, overrides, message):
  out = tmp_path / "run"
  with pytest.raises(UserError) as e:
    fit(str(data_dir), str(out), "default", progress=False, **overrides)
  assert message in str(e.value), str(e.value)
  assert not out.exists()


def test_overrides_take_numpy_values_and_one_number_for_a_list():
  from doi_jax.train import _column_text
  assert _column_text(2, "--projection") == "2" and _column_text(np.array([0, 3]), "--projection") == "0,3"
  _, cfg = configs.resolve(NAMED, "default", {"epsilon": 2, "batch_size": np.int64(16), "gamma": np.float32(0.5),
                                              "value_hidden": np.array([8, 4]), "seed": np.array(3), "mu_lr": 1})
  assert cfg.epsilon == (2.0,) and type(cfg.epsilon[0]) is float
  assert cfg.batch_size == 16 and type(cfg.batch_size) is int
  assert cfg.gamma == 0.5 and type(cfg.gamma) is float
  assert cfg.value_hidden == (8, 4) and all(type(h) is int for h in cfg.value_hidden)
  assert cfg.seed == 3 and type(cfg.seed) is int and cfg.mu_lr == 1.0 and type(cfg.mu_lr) is float
  assert configs.resolve(NAMED, "default", {"epsilon": np.array([0.0, 1.0])})[1].epsilon == (0.0, 1.0)
  from doi_jax.domino.config import NAMED as CNAMED
  with pytest.raises(UserError, match=r"'domino.num_iterations' is 2.5, not an integer"):
    configs.resolve(CNAMED, "smoke", {"domino": {"num_iterations": 2.5}})


# ------------------------------------------------------------------ 2. expert_share
def test_expert_share_takes_numpy_numbers_and_refuses_booleans(data_dir):
  off, ex = dataset.load_pair(data_dir, expert_share=np.float32(0.5))
  assert off.attrs["expert_share"] == 0.5 and 0 < ex.observations.shape[0] < off.num_rows
  for bad in (True, np.bool_(True), "0.5", 0.0, float("nan")):
    with pytest.raises(UserError, match=r"--expert-share .*: must be a fraction in \(0, 1\]"):
      dataset.load_pair(data_dir, expert_share=bad)


# ------------------------------------------------------------------ 3. a boolean projection mask
def test_a_boolean_projection_mask_is_refused_everywhere(data_dir, tmp_path):
  with pytest.raises(UserError, match="attribute 'projection' .*not a boolean mask"):
    dataset.DatasetWriter(tmp_path / "w.hdf5", attrs={"projection": [False, True]})
  path = _copy_with(data_dir, tmp_path / "native", lambda f: f.attrs.__setitem__("projection", np.array([True, False])))
  with pytest.raises(UserError, match=r"offline.hdf5: attribute 'projection' \[True, False\]: a projection is a list "
                                      r"of observation column indices, not a boolean mask"):
    dataset.load_offline(path)
  obs = np.zeros((6, 2), np.float32) + np.arange(6)[:, None]
  term, tout = np.zeros(6, bool), np.eye(6, dtype=bool)[2] | np.eye(6, dtype=bool)[5]
  d4rl = write_d4rl(tmp_path / "d4rl.hdf5", obs, np.zeros((6, 1)), np.zeros(6), term, tout,
                    attrs={"projection": np.array([True, False])})
  with pytest.raises(UserError, match="d4rl.hdf5: attribute 'projection' .*not a boolean mask"):
    dataset.load_offline(d4rl)


# ------------------------------------------------------------------ 4. policy_apply's indices
def test_policy_apply_refuses_concrete_integer_arrays_out_of_range():
  net = policy_network(2, (4,))
  params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3)), jnp.zeros((1, 3)))
  stacked = jax.tree.map(lambda x: jnp.stack([x, x]), params)  # 2 sweep entries
  act = make_inference_fn(stacked, np.zeros(3), np.ones(3), act_dim=2, hidden=(4,), num_skills=3)
  obs = jnp.zeros((3, 3))
  for e, z, what in [(jnp.int32(5), 0, "eps_index 5 out of range: the run has 2"),
                     (np.array(5), 0, "eps_index 5 out of range: the run has 2"),
                     (np.int64(-1), 0, "eps_index -1 out of range"),
                     (0, np.array([1, 9, 9]), "skill 9 out of range: the run has 3 (0 … 2)"),
                     (0, jnp.array([-1, 0, 1]), "skill -1 out of range")]:
    with pytest.raises(IndexError, match=re.escape(what)):
      act(obs, e, z)
  assert act(obs, jnp.int32(1), np.array([0, 1, 2])).shape == (3, 2)
  assert jax.jit(act)(obs, 1, jnp.array([0, 1, 2])).shape == (3, 2)  # traced: not checked


# ------------------------------------------------------------------ 5. infos labels
def test_share_tables_take_string_and_nan_labels(data_dir, tmp_path):
  def source(f):
    n = f["observations"].shape[0]
    f["infos/source"] = np.where(np.arange(n) < n // 4, b"expert", b"other")  # fixed-length bytes, as h5py reads
  off = dataset.load_offline(_copy_with(data_dir, tmp_path / "s", source))
  ones = {"eta": np.ones((1, 2, off.num_rows)), "epsilon": np.zeros(1), "eta_expert": np.ones(off.num_rows)}
  by = {b["by"]: b for b in offline_metrics(ones, off)["behaviour_share"]}
  assert by["infos/source"]["labels"] == ["expert", "other"] and by["infos/source"]["row_share"] == [0.25, 0.75]
  n = 6
  ratios = {"eta": np.ones((1, 2, n), np.float32), "epsilon": np.zeros(1), "eta_expert": np.ones(n, np.float32)}
  infos = {"source": np.array([b"a", b"b", b"a", b"c", b"a", b"b"]),
           "skill": np.array([0.0, 1.0, np.nan, 1.0, 0.0, np.nan]),
           "checkpoint": np.array(["x", "y", "x", "x", "y", "y"], dtype=object)}
  out = offline_metrics(ratios, SimpleNamespace(num_rows=n, infos=infos))
  by = {b["by"]: b for b in out["behaviour_share"]}
  assert by["infos/source"]["labels"] == ["a", "b", "c"]
  np.testing.assert_allclose(by["infos/source"]["row_share"], [3 / 6, 2 / 6, 1 / 6])
  assert by["infos/skill"]["labels"] == [0, 1, "nan"]
  np.testing.assert_allclose(by["infos/skill"]["share"][0][0], [2 / 6, 2 / 6, 2 / 6])
  assert by["infos/checkpoint"]["labels"] == ["x", "y"]


def test_is_expert_must_be_a_zero_one_flag(data_dir, tmp_path):
  path = _copy_with(data_dir, tmp_path / "d", lambda f: _set(f, "infos/is_expert",
                                                             np.full(f["observations"].shape[0], 7, np.int32)))
  with pytest.raises(UserError, match=r"offline.hdf5: 'infos/is_expert' must be a 0/1 flag per row, but holds the "
                                      r"value 7 \(first at row 0"):
    dataset.load_offline(path)


# ------------------------------------------------------------------ 6. messages
def test_flags_not_zero_one_floats_beyond_float32_and_minari_total_steps(data_dir, tmp_path):
  def two(f):
    t = f["timeouts"][()].astype(np.int32)
    t[3] = 2
    _set(f, "timeouts", t)
  with pytest.raises(UserError, match=r"'timeouts' must be boolean \(or 0/1\), but holds the value 2 \(first at "
                                      r"index \(3,\)\)"):
    dataset.load_offline(_copy_with(data_dir, tmp_path / "t", two))

  def huge(f):
    o = f["observations"][()].astype(np.float64)
    o[1, 1] = 1e300
    _set(f, "observations", o)
  with warnings.catch_warnings():
    warnings.simplefilter("error")  # numpy's overflow RuntimeWarning of the cast would fail the test
    with pytest.raises(UserError, match=r"'observations' exceeds the float32 range .*1e\+300 at index \(1, 1\)"):
      dataset.load_offline(_copy_with(data_dir, tmp_path / "h", huge))

  eps = [_episode(3), _episode(4, start=10.0)]
  root = write_minari(tmp_path / "mn", eps, _space("Box", (3,)), act_dim=2, extra_meta={"total_steps": 9})
  with pytest.raises(UserError, match="total_steps is 9 but its 2 episodes hold 7 steps"):
    dataset.load_offline(root)


# ------------------------------------------------------------------ 7. notes on the episode structure
def test_notes_on_rows_that_are_not_episodes(data_dir, tmp_path, capsys):
  capsys.readouterr()
  dataset.load_offline(data_dir / "offline.hdf5")
  assert "note:" not in capsys.readouterr().err  # the synthetic data are episodes of transitions

  def no_ends(f):
    n = f["observations"].shape[0]
    _set(f, "terminals", np.zeros(n, bool))
    _set(f, "timeouts", np.zeros(n, bool))
  dataset.load_offline(_copy_with(data_dir, tmp_path / "e", no_ends))
  err = capsys.readouterr().err
  assert "offline.hdf5: no episode ends (terminals/timeouts all 0): the whole file is read as one episode" in err

  def shuffled(f):
    rng = np.random.default_rng(0)
    perm = rng.permutation(f["observations"].shape[0])
    for k in ("observations", "next_observations", "actions"):
      _set(f, k, f[k][()][perm])
  dataset.load_offline(_copy_with(data_dir, tmp_path / "s", shuffled))
  err = capsys.readouterr().err
  assert re.search(r"offline.hdf5: next_observations differ from the next row's observations within episodes on "
                   r"(9\d|100) % of rows", err), err
