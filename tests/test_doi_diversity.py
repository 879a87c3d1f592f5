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


def _two_gaits(out, n_ep: int = 60, t_len: int = 20, seed: int = 0):
  """D_O: episodes of three behaviours, two 'gaits' that move alike in Π(s) (column 0, the velocity, ≈ 1) and
  differ only in column 1 (+1 / −1), and one that stands (velocity ≈ 0); D_E: states of both gaits. infos/skill
  names each row's behaviour (0, 1: the gaits; 2: standing)."""
  from doi_jax.dataset import write_dataset
  rng = np.random.default_rng(seed)
  beh = np.repeat(np.arange(n_ep) % 3, t_len)
  n = beh.size

  def states(b):
    v = np.where(b == 2, 0.0, 1.0) + 0.1 * rng.normal(size=b.size)
    g = np.select([b == 0, b == 1], [1.0, -1.0], 0.0) + 0.2 * rng.normal(size=b.size)
    return np.stack([v, g, rng.normal(size=b.size)], 1).astype(np.float32)
  obs, nxt = states(beh), states(beh)
  timeouts = np.zeros(n, bool)
  timeouts[t_len - 1::t_len] = True
  attrs = {"projection": [0]}
  write_dataset(out / "offline.hdf5", {"observations": obs, "next_observations": nxt, "terminals": np.zeros(n, bool),
                                       "timeouts": timeouts, "actions": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
                                       "infos/skill": beh.astype(np.int32)}, attrs)
  write_dataset(out / "expert.hdf5", {"observations": states(np.arange(400) % 2)}, attrs)
  return out


def _gait_masses(run, behaviour: np.ndarray) -> np.ndarray:
  """Each skill's share of its η mass on gait 0 and on gait 1, [Z, 2] (of the one sweep entry)."""
  eta = np.load(run / "ratios.npz")["eta"][0]
  return np.stack([eta[:, behaviour == b].sum(-1) for b in (0, 1)], 1) / eta.sum(-1, keepdims=True)


def test_disc_projection_lets_skills_differ_in_what_pi_does_not_see(tmp_path):
  """Two gaits share Π(s); only column 1 tells them apart. With `--disc-projection 1` each skill takes one gait
  (> 85 % of its mass) and the two take different ones. With the discriminator on Π the gaits are alike to it, and
  one skill keeps both (measured over seeds 0, 1, 3: its larger gait share 0.32–0.46, the other skill's landing on
  one gait or the other by chance). Fails if the discriminator is fed Π(s) whatever the option says."""
  from doi_jax.dataset import load_offline
  data = _two_gaits(tmp_path / "data")
  behaviour = load_offline(data / "offline.hdf5").infos["skill"]
  args = [*SMALL[:-3], "--num-skills", "2", "--epsilon", "1", "--no-progress"]
  mass = {}
  for name, extra in (("pi", []), ("gait", ["--disc-projection", "1"])):
    run = tmp_path / name
    assert cli_main(["train", "--data", str(data), "--out", str(run), *args, *extra]) == 0
    mass[name] = _gait_masses(run, behaviour)
  gait, pi = mass["gait"], mass["pi"]
  assert gait.max(1).min() > 0.85 and set(gait.argmax(1)) == {0, 1}, mass
  assert pi.max(1).min() < 0.7, mass
