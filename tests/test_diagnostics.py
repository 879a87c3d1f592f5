"""The k-NN yardsticks for the SMODICE expert (doi_jax/doi/diagnostics.py) and the study script that reports them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from doi_jax.doi.diagnostics import expert_row_ceiling, knn_log_ratio, standardize
from doi_jax.synthetic import write_synthetic
from repo_scripts import load_script


def test_knn_log_ratio_matches_two_gaussians():
  # d_pos = N(1, 1), d_neg = N(0, 1): log d_pos/d_neg = x − 1/2. Unequal class sizes check the prior correction.
  rng = np.random.default_rng(0)
  pos, neg = rng.normal(1.0, 1.0, (8000, 1)), rng.normal(0.0, 1.0, (32000, 1))
  x = np.linspace(-0.5, 1.5, 21)[:, None]
  est = knn_log_ratio(x, pos, neg, k=400)
  err = np.abs(est - (x[:, 0] - 0.5))  # k-NN noise: ≈ 1/sqrt(k·p·(1−p)) ≈ 0.1 nats per point
  assert err.mean() < 0.1 and err.max() < 0.3, err
  # Without the prior correction log(n_neg/n_pos) = log 4 every estimate would be 1.4 nats low.
  assert abs(np.mean(est - (x[:, 0] - 0.5))) < 0.1


def test_knn_log_ratio_is_finite_where_one_class_is_absent():
  pos, neg = np.zeros((50, 2)), np.ones((50, 2))
  est = knn_log_ratio(np.array([[0.0, 0.0], [1.0, 1.0]]), pos, neg, k=10)
  assert np.all(np.isfinite(est)) and est[0] > 2.5 and est[1] < -2.5


def test_expert_row_ceiling_separable_and_indistinguishable():
  rng = np.random.default_rng(1)
  other = rng.normal(0.0, 1.0, (4000, 2))
  # Separable: expert rows far from everything else -> every neighbour of an expert state is an expert row.
  expert = rng.normal(10.0, 0.1, (40, 2))
  rows, lab = np.concatenate([other, expert]), np.r_[np.zeros(4000, bool), np.ones(40, bool)]
  assert expert_row_ceiling(rows, lab, rng.normal(10.0, 0.1, (200, 2)), k=16) > 0.95
  # Indistinguishable: the expert rows come from the same distribution -> the ceiling is their row share.
  rows = rng.normal(0.0, 1.0, (4040, 2))
  share = expert_row_ceiling(rows, lab, rng.normal(0.0, 1.0, (2000, 2)), k=64)
  assert abs(share - 40 / 4040) < 0.006


def test_diagnostics_bad_input():
  with pytest.raises(ValueError, match="one width"):
    knn_log_ratio(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 1)))
  with pytest.raises(ValueError, match="k = 10"):
    knn_log_ratio(np.zeros((1, 1)), np.zeros((3, 1)), np.zeros((3, 1)), k=10)
  with pytest.raises(ValueError, match="labels"):
    expert_row_ceiling(np.zeros((5, 1)), np.zeros(4, bool), np.zeros((2, 1)))
  np.testing.assert_allclose(standardize(np.array([[1.0], [3.0]]), np.array([[1.0], [3.0]]))[:, 0], [-1, 1],
                             atol=1e-6)


def _study():
  return load_script("experiments/expert_ratio_study.py")


def test_expert_ratio_study_writes_every_yardstick(tmp_path):
  data = write_synthetic(tmp_path / "data", n_episodes=40, episode_length=20, expert_fraction=0.1,
                         n_expert_episodes=10, seed=0)
  out = tmp_path / "study.json"
  rc = _study().main(["--data", str(data), "--gp-weights", "0", "--classifier-steps", "10",
                      "--expert-value-steps", "10", "--oracle-gaps", "4", "--knn", "16", "--out", str(out)])
  assert rc == 0
  res = json.loads(out.read_text())
  assert [r.get("gp_weight", r.get("oracle_gap")) for r in res["runs"]] == [0.0, 4.0]
  for share in (res["runs"][0]["eta_expert_share_on_expert_rows"], res["knn"]["pi_ceiling_share_on_expert_rows"],
                res["knn"]["knn_reward_eta_share_on_expert_rows"]):
    assert 0.0 <= share <= 1.0
  # The synthetic expert drives to (1, 0), away from the other behaviours: its rows outweigh their 10 % share.
  assert res["knn"]["pi_ceiling_share_on_expert_rows"] > 0.2
  assert res["knn"]["knn_reward_expert_rows_mean"] > res["knn"]["knn_reward_other_rows_mean"]


def test_expert_ratio_study_refuses_a_dataset_without_expert_labels(tmp_path, capsys):
  data = write_synthetic(tmp_path / "data", n_episodes=10, episode_length=10, seed=0)
  import h5py
  with h5py.File(data / "offline.hdf5", "a") as f:
    del f["infos/is_expert"]
  assert _study().main(["--data", str(data), "--out", str(tmp_path / "s.json")]) == 2
  assert "infos/is_expert" in capsys.readouterr().err
  assert not (tmp_path / "s.json").exists()


def test_expert_ratio_study_refuses_more_neighbours_than_rows(tmp_path, capsys):
  data = write_synthetic(tmp_path / "data", n_episodes=10, episode_length=10, seed=0)
  assert _study().main(["--data", str(data), "--knn", "100000", "--out", str(tmp_path / "s.json")]) == 2
  assert "--knn 100000" in capsys.readouterr().err
  assert not (tmp_path / "s.json").exists()
