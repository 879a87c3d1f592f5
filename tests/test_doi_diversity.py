"""DOI's headline claim on a small offline dataset: a larger KL budget ε gives more diverse skills.

Fig. 2b of the paper: the mean pairwise E_{D_O}‖η_zi − η_zj‖₁ rises with ε. At ε = 0 the
skills are pinned to the expert (σ(μ) → 1) and differ only by value-net noise; with room
(ε = 2) the discriminator reward drives the skills' ratios apart.
"""

from __future__ import annotations

import numpy as np
import pytest

from doi_jax.cli import main as cli_main
from doi_jax.synthetic import write_synthetic

SMALL = ["--config", "default", "--num-skills", "3", "--batch-size", "128", "--outer-steps", "16",
         "--grad-steps", "40", "--classifier-steps", "300", "--expert-value-steps", "400",
         "--expert-policy-steps", "50", "--value-hidden", "32", "32", "--policy-hidden", "16",
         "--disc-hidden", "32", "32", "--classifier-hidden", "32", "--disdain-members", "4",
         "--checkpoint-every", "16", "--epsilon", "0", "2"]


def _pairwise_l1(eta: np.ndarray) -> np.ndarray:
  """eta [E, Z, N] -> mean over skill pairs of mean_N |η_i − η_j|, per sweep entry [E]."""
  z = eta.shape[1]
  pairs = [(i, j) for i in range(z) for j in range(i + 1, z)]
  return np.array([np.mean([np.abs(e[i] - e[j]).mean() for i, j in pairs]) for e in eta])


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("div"), n_episodes=40, episode_length=50, seed=3)


def test_l1_distance_of_skill_ratios_rises_with_epsilon(data_dir, tmp_path):
  run = tmp_path / "run"
  assert cli_main(["train", "--data", str(data_dir), "--out", str(run), *SMALL]) == 0
  r = np.load(run / "ratios.npz")
  l1 = _pairwise_l1(r["eta"])
  assert r["epsilon"].tolist() == [0.0, 2.0]
  # measured: l1 ≈ [0.39, 1.99]; with --disc-reward-scale 1 (eq. 19 literally) [0.32, 0.24].
  assert l1[1] > 0.5 and l1[1] > 3 * l1[0], l1
