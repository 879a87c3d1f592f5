"""`doi collect`: the checkpoint mixture, the expert share, valid files, deterministic resume after
an interruption, and clear messages for bad input. Runs on the fake env (same interface as
Solo12, compiles in seconds) with the tiny `smoke` config."""

import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from doi_jax import collect
from doi_jax.dataset import load_expert, load_offline
from doi_jax.domino.config import NAMED
from doi_jax.errors import UserError
from repo_scripts import load_script

CFG = dataclasses.replace(NAMED["smoke"], env="fake_locomotion", offline_episodes=64)


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
  out = tmp_path_factory.mktemp("collect") / "data"
  summary = collect.collect(CFG, out, progress=False)
  offline = load_offline(out / "offline.hdf5")
  return out, summary, offline, load_expert(out / "expert.hdf5", offline)


def test_files_pass_the_dataset_validator(collection):
  out, summary, offline, expert = collection
  T = CFG.episode_length
  assert offline.num_rows == CFG.offline_episodes * T and summary["rows"]["offline"] == offline.num_rows
  assert expert.observations.shape == (CFG.expert_episodes * T, 48)    # no skill one-hot
  assert offline.obs_dim == 48 and offline.act_dim == 12 and np.abs(offline.actions).max() <= 1.0
  assert offline.projection.tolist() == [0, 1, 5] and offline.attrs["env"] == "fake_locomotion"
  assert json.loads(offline.attrs["config"])["offline_episodes"] == CFG.offline_episodes
  for key in ("skill", "checkpoint", "is_expert", "base_height", "qpos", "qvel"):
    assert key in offline.infos
  assert offline.infos["qpos"].shape == (offline.num_rows, 19)
  # Episode structure: s' is the next row's s inside an episode; after a terminal or time-out the
  # next row starts a new episode; every window of T rows ends one.
  starts = offline.init_mask[1:]
  cont = np.all(offline.next_observations[:-1] == offline.observations[1:], axis=1)
  assert np.all(cont | starts)
  ends = offline.terminals | offline.timeouts
  assert ends.reshape(-1, T)[:, -1].all()
  assert not np.any(offline.terminals & offline.timeouts)
  assert offline.terminals.any()      # the fake robot falls sometimes: terminations are flagged


def test_mixture_proportions_and_expert_fraction(collection):
  out, summary, offline, expert = collection
  T = CFG.episode_length
  iters = np.asarray(CFG.domino.checkpoint_iters)
  is_exp = offline.infos["is_expert"].astype(bool)
  n_exp = max(1, round(CFG.offline_episodes * CFG.expert_fraction))
  assert is_exp.sum() == n_exp * T
  rest = CFG.offline_episodes - n_exp
  counts = np.array([np.sum((offline.infos["checkpoint"] == it) & ~is_exp) for it in iters]) / T
  assert counts.sum() == rest
  np.testing.assert_allclose(counts / rest, np.asarray(CFG.mixture) / sum(CFG.mixture), atol=1.0 / rest)
  assert counts.tolist() == collect.split_counts(rest, CFG.mixture)
  # All skills of each checkpoint; the expert is skill 0 of the last checkpoint.
  first = offline.infos["checkpoint"] == iters[0]
  assert set(np.unique(offline.infos["skill"][first])) == set(range(CFG.domino.num_skills))
  assert np.all(offline.infos["skill"][is_exp] == 0) and np.all(offline.infos["checkpoint"][is_exp] == iters[-1])


def test_split_counts_is_exact_and_proportional():
  assert collect.split_counts(3975, NAMED["paper"].mixture) == [1988, 994, 497, 248, 124, 124]
  assert sum(collect.split_counts(7, (0.5, 0.25, 0.25))) == 7


def test_expert_file_is_deterministic_skill_0_of_the_last_checkpoint(collection):
  out, _, offline, expert = collection
  with h5py.File(out / "expert.hdf5") as f:
    assert np.all(f["infos/skill"][:] == 0) and np.all(f["infos/is_expert"][:])
    assert np.all(f["infos/checkpoint"][:] == CFG.domino.checkpoint_iters[-1])
    assert f.attrs["kind"] == "expert"


def test_expert_skill_picks_the_expert(collection, tmp_path):
  # expert_skill names the skill of the last checkpoint that plays the expert, in expert.hdf5 and in D_O's
  # expert rows; the other offline rows are those of the default.
  # (num_iterations is the folder's business: checkpoints past the config's own run length are fine.)
  cfg = dataclasses.replace(CFG, domino_checkpoints=str(collection[0] / "training"), expert_skill=2,
                            domino=dataclasses.replace(CFG.domino, num_iterations=2))
  collect.collect(cfg, tmp_path / "s2", progress=False)
  with h5py.File(tmp_path / "s2" / "expert.hdf5") as f, h5py.File(collection[0] / "expert.hdf5") as ref:
    assert np.all(f["infos/skill"][:] == 2) and np.all(f["infos/is_expert"][:])
    assert not np.allclose(f["actions"][:], ref["actions"][:])
  with h5py.File(tmp_path / "s2" / "offline.hdf5") as f, h5py.File(collection[0] / "offline.hdf5") as ref:
    is_exp = f["infos/is_expert"][:].astype(bool)
    assert is_exp.any() and np.all(f["infos/skill"][:][is_exp] == 2)
    np.testing.assert_array_equal(f["actions"][:][~is_exp], ref["actions"][:][~is_exp])
  with pytest.raises(UserError, match=r"--expert-skill 5: the skills are 0 … 4"):
    collect.collect(dataclasses.replace(CFG, expert_skill=5), tmp_path / "bad", progress=False)
  assert not (tmp_path / "bad").exists()


def _arrays(path):
  with h5py.File(path) as f:
    out = {}
    f.visititems(lambda k, v: out.__setitem__(k, v[:]) if isinstance(v, h5py.Dataset) else None)
    return out, dict(f.attrs)


def test_resume_after_interruptions_gives_the_same_files(collection, tmp_path):
  ref_dir = collection[0]
  out = tmp_path / "data"
  with pytest.raises(KeyboardInterrupt):          # killed during training
    collect.collect(CFG, out, progress=False, stop_training_after=2)
  assert not (out / "offline.hdf5").exists() and not (out / "training" / "done.json").exists()

  def interrupt(which, chunk):
    if which == collect.OFFLINE_FILE and chunk == 1:
      raise KeyboardInterrupt
  with pytest.raises(KeyboardInterrupt):          # killed while writing offline.hdf5
    collect.collect(CFG, out, progress=False, interrupt=interrupt)
  assert not (out / "offline.hdf5").exists() and not list(out.glob("*.tmp"))
  collect.collect(CFG, out, progress=False)
  iters = [json.loads(line)["iteration"] for line in (out / "training" / "metrics.jsonl").read_text().splitlines()]
  assert iters == sorted(set(iters)) and iters[-1] == CFG.domino.num_iterations
  for name in collect.DATA_FILES:
    (a, a_attrs), (b, b_attrs) = _arrays(ref_dir / name), _arrays(out / name)
    assert a.keys() == b.keys()
    for k in a:
      np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}:{k}")
    assert {k: str(v) for k, v in a_attrs.items()} == {k: str(v) for k, v in b_attrs.items()}


def test_finished_collection_is_reused(collection):
  out = collection[0]
  before = (out / "offline.hdf5").stat().st_mtime_ns
  collect.collect(CFG, out, progress=False)
  assert (out / "offline.hdf5").stat().st_mtime_ns == before


def test_collection_from_finished_checkpoints_equals_training_there(collection, tmp_path):
  # `domino_checkpoints` draws the episodes from a finished training folder: the files are the
  # ones a collection that trained those checkpoints itself wrote (same seed, same policies).
  ref = collection[0]
  cfg = dataclasses.replace(CFG, domino_checkpoints=str(ref / "training"))
  summary = collect.collect(cfg, tmp_path / "d", progress=False)
  assert summary["rows"] == collection[1]["rows"]
  for name in collect.DATA_FILES:
    with h5py.File(ref / name) as a, h5py.File(tmp_path / "d" / name) as b:
      for key in ("observations", "actions", "rewards", "infos/checkpoint", "infos/skill"):
        np.testing.assert_array_equal(a[key][()], b[key][()])
  assert not (tmp_path / "d" / "training" / "resume").exists() or not any((tmp_path / "d" / "training" / "resume").iterdir())


def test_checkpoint_folder_bad_input(collection, tmp_path):
  with pytest.raises(UserError, match="neither a shipped set.*nor a folder"):
    collect.collect(dataclasses.replace(CFG, domino_checkpoints=str(tmp_path / "nope")), tmp_path / "a", progress=False)
  assert not (tmp_path / "a").exists()
  unfinished = tmp_path / "unfinished"
  unfinished.mkdir()
  with pytest.raises(UserError, match="done.json missing"):
    collect.collect(dataclasses.replace(CFG, domino_checkpoints=str(unfinished)), tmp_path / "b", progress=False)
  bad_iters = dataclasses.replace(CFG, domino_checkpoints=str(collection[0] / "training"),
                                  domino=dataclasses.replace(CFG.domino, checkpoint_iters=(0, 1, 2, 3, 4, 7),
                                                             num_iterations=7))
  with pytest.raises(UserError, match=r"lacks iterations \[7\]"):
    collect.collect(bad_iters, tmp_path / "c", progress=False)
  # A training folder with no collect.json beside it does not say which networks it holds: a config whose
  # networks differ is refused before anything is written.
  bare = tmp_path / "bare" / "training"
  shutil.copytree(collection[0] / "training", bare)
  other_net = dataclasses.replace(CFG, domino_checkpoints=str(bare),
                                  domino=dataclasses.replace(CFG.domino, hidden_sizes=(8, 8)))
  with pytest.raises(UserError, match="networks do not match"):
    collect.collect(other_net, tmp_path / "e", progress=False)
  assert not any((tmp_path / n).exists() for n in "bce")


def test_checkpoints_bring_their_own_networks(collection, tmp_path, capsys):
  # The collect.json beside a training folder records the networks its policies have: a config with other
  # network fields collects the same files as the folder's own config, and its collect.json says what was used.
  other = dataclasses.replace(CFG, domino_checkpoints=str(collection[0] / "training"),
                              domino=dataclasses.replace(CFG.domino, hidden_sizes=(8, 8), obs_clip=2.0))
  collect.collect(other, tmp_path / "f", progress=False)
  assert "domino.hidden_sizes=(16,)" in capsys.readouterr().out
  with h5py.File(collection[0] / "offline.hdf5") as a, h5py.File(tmp_path / "f" / "offline.hdf5") as b:
    np.testing.assert_array_equal(a["actions"][()], b["actions"][()])
  used = json.loads((tmp_path / "f" / "collect.json").read_text())["domino"]
  assert used["hidden_sizes"] == [16] and used["obs_clip"] == CFG.domino.obs_clip
  collect.collect(other, tmp_path / "f", progress=False)   # the same command again resumes (config unchanged)


def test_bad_input_messages(tmp_path, collection):
  with pytest.raises(UserError, match="unknown config .nope.*known:.*default"):
    collect.main(["--config", "nope", "--out", str(tmp_path / "x")])
  with pytest.raises(UserError, match="--out DIR is required"):
    collect.main(["--config", "smoke"])
  full = tmp_path / "full"
  full.mkdir()
  (full / "notes.txt").write_text("mine")
  with pytest.raises(UserError, match="not empty.*--force"):
    collect.collect(CFG, full, progress=False)
  assert (full / "notes.txt").exists()
  # --force replaces this command's own outputs only.
  (full / "training").mkdir()
  (full / "offline.hdf5").write_text("old")
  collect.prepare_out(full, CFG, force=True)
  assert (full / "notes.txt").exists() and not (full / "training").exists()
  assert not (full / "offline.hdf5").exists() and (full / "collect.json").exists()
  other = dataclasses.replace(CFG, seed=1)
  with pytest.raises(UserError, match="different config.*seed"):
    collect.collect(other, collection[0], progress=False)
  broken = tmp_path / "broken"
  broken.mkdir()
  (broken / "collect.json").write_text("{half")
  with pytest.raises(UserError, match="half-written"):
    collect.collect(CFG, broken, progress=False)
  with pytest.raises(UserError, match="mixture has 2 shares"):
    collect.collect(dataclasses.replace(CFG, mixture=(0.5, 0.5)), tmp_path / "y", progress=False)
  afile = tmp_path / "afile"
  afile.write_text("")
  with pytest.raises(UserError, match="not a folder"):
    collect.collect(CFG, afile, progress=False)


@pytest.mark.slow
def test_real_solo12_rows_load_as_a_dataset(tmp_path):
  # The collection rollout on the real MJX env (untrained policy, 2 short windows): rows have the
  # contract's shapes and the written file passes the loader.
  import jax
  from doi_jax.dataset import DatasetWriter
  from doi_jax.domino import trainer
  cfg = dataclasses.replace(NAMED["smoke"], episode_length=6, collect_envs=2)
  env = trainer.make_env("solo12_locomotion", cfg.command, cfg.episode_length)
  tr = trainer.Trainer(env, cfg.domino)
  pol = tr.init_policy(jax.random.PRNGKey(0))
  stack = lambda t: jax.tree.map(lambda x: np.stack([x] * len(cfg.domino.checkpoint_iters)), t)
  chunk_fn = collect.make_chunk_fn(env, tr.policy, cfg.episode_length)
  spec = np.array([[0, 3, 0], [5, 0, 1]])
  rows = jax.device_get(chunk_fn(stack(pol["actor"]), stack(pol["normalizer"]), spec, jax.random.PRNGKey(1)))
  out = collect.rows_of_chunk(rows, spec, 2, cfg.domino.checkpoint_iters)
  assert out["observations"].shape == (12, 48) and out["infos/qpos"].shape == (12, 19)
  assert out["infos/qvel"].shape == (12, 18) and np.all(np.isfinite(out["observations"]))
  with DatasetWriter(tmp_path / "offline.hdf5", {"env": "solo12_locomotion", "projection": [0, 1, 5]}) as w:
    w.append(out)
  data = load_offline(tmp_path / "offline.hdf5")
  assert data.timeouts[[5, 11]].all() and data.infos["skill"].tolist() == [3] * 6 + [0] * 6


def test_shipped_set_by_name(collection, tmp_path, monkeypatch):
  # tools/ship_domino_checkpoints.py installs a training folder as a named set (no resume states, a MANIFEST
  # with the command); `domino_checkpoints=NAME` then collects the same files as the folder itself.
  ship = load_script("tools/ship_domino_checkpoints.py")
  shipped = tmp_path / "shipped"
  ship.ship(collection[0], "toy_set", command="doi collect --config smoke", device="cpu", dest=shipped)
  manifest = json.loads((shipped / "toy_set" / "MANIFEST.json").read_text())
  assert manifest["command"] == "doi collect --config smoke" and manifest["policies"] == [0, 1, 2, 3, 4, 5]
  assert not (shipped / "toy_set" / "resume").exists() and not (shipped / "toy_set" / "resume_portable").exists()
  with pytest.raises(SystemExit, match="exists; pass --force"):
    ship.ship(collection[0], "toy_set", command="x", device="cpu", dest=shipped)
  monkeypatch.setattr(collect, "SHIPPED_DIR", shipped)
  assert collect.shipped_sets() == ["toy_set"]
  before = sorted(str(p.relative_to(shipped)) for p in shipped.rglob("*"))
  collect.collect(dataclasses.replace(CFG, domino_checkpoints="toy_set"), tmp_path / "d", progress=False)
  # collecting reads the set and writes nothing into it (it may sit in a folder the user cannot write)
  assert sorted(str(p.relative_to(shipped)) for p in shipped.rglob("*")) == before
  for name in collect.DATA_FILES:
    with h5py.File(collection[0] / name) as a, h5py.File(tmp_path / "d" / name) as b:
      np.testing.assert_array_equal(a["observations"][()], b["observations"][()])


def test_obstacle_probe_runs_the_datas_own_policies(collection):
  """experiments/obstacle_geometry.py --data-policies ITER: the data's DOMINO policies, rebuilt from the offline file's
  config and DATA/training, give back the deterministic expert rows' actions for the expert skill (and not for the
  other skills); an iteration that was not saved is refused by name."""
  out, _, offline, _ = collection
  probe = load_script("experiments/obstacle_geometry.py")
  rows = np.flatnonzero(offline.infos["is_expert"])[:7]
  assert rows.size == 7
  last = CFG.domino.checkpoint_iters[-1]
  assert set(offline.infos["checkpoint"][rows]) == {last}
  apply, z, it = probe.data_policies(offline, out, -1, rows.size)  # -1: the last checkpoint
  assert z == CFG.domino.num_skills and it == last
  obs = np.broadcast_to(offline.observations[rows], (z,) + offline.observations[rows].shape)
  actions = np.asarray(apply(obs))
  assert actions.shape == (z, rows.size, offline.actions.shape[1])
  np.testing.assert_allclose(actions[CFG.expert_skill], offline.actions[rows], atol=1e-5)
  others = [k for k in range(z) if k != CFG.expert_skill]
  assert all(np.abs(actions[k] - offline.actions[rows]).max() > 1e-3 for k in others)
  for bad in (last + 1, -7):
    with pytest.raises(UserError, match=rf"--data-policies {bad}: the collection has 6 checkpoints"):
      probe.data_policies(offline, out, bad, 2)


@pytest.mark.parametrize("name", collect.shipped_sets())
def test_every_shipped_set_restores_here(name):
  # A set may have been trained on another kind of device (solo12_paper on a GPU: its arrays were saved with a
  # cuda:0 sharding); its policies must restore on this one, with the networks its collect.json records.
  import jax
  from doi_jax.domino import trainer
  src = collect.resolve_checkpoints(name)
  cfg = collect.adopt_folder_networks(dataclasses.replace(NAMED["paper"], domino_checkpoints=name), src,
                                      log=lambda _: None)
  iters = json.loads((src / "done.json").read_text())["checkpoint_iters"]
  env = trainer.make_env(cfg.env, cfg.command, cfg.episode_length)
  pols = trainer.load_policies(trainer.Trainer(env, cfg.domino), src, iters)
  assert len(pols) == len(iters) == 6
  for pol in pols:
    leaves = jax.tree_util.tree_leaves(pol)
    assert leaves and all(np.all(np.isfinite(np.asarray(x, dtype=np.float64))) for x in leaves)
  assert "solo12_paper" in collect.shipped_sets() and "solo12_cpu" in collect.shipped_sets()
