"""Bad input found by fuzzing the command line: each case is refused with exit status 2 and one line that names the
option, file or key, and nothing is written or touched (see doi_jax/errors.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from doi_jax import dataset, train
from doi_jax.cli import main as cli_main
from doi_jax.doi.config import DEFAULT
from doi_jax.errors import UserError
from doi_jax.synthetic import write_synthetic

# The smallest `doi train` that runs every phase (as tests/test_doi_train.py and tests/test_eval.py).
TINY = ["--num-skills", "2", "--batch-size", "16", "--outer-steps", "4", "--grad-steps", "2",
        "--classifier-steps", "5", "--expert-value-steps", "5", "--expert-policy-steps", "5",
        "--value-hidden", "8", "--policy-hidden", "8", "--disc-hidden", "8", "--classifier-hidden", "8",
        "--disdain-members", "2", "--checkpoint-every", "2", "--epsilon", "0", "1"]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  return write_synthetic(tmp_path_factory.mktemp("syn"), n_episodes=10, episode_length=30, seed=0)


def _tree(path: Path) -> dict[str, bytes | None]:
  """Every file and folder under `path` (folders: None), for "nothing was touched"."""
  return {str(p.relative_to(path)): (p.read_bytes() if p.is_file() else None) for p in sorted(path.rglob("*"))}


def _refused(argv: list[str], capsys, *needles: str) -> str:
  """Runs `doi ARGV`: exit 2, one line on stderr holding every needle; returns that line."""
  capsys.readouterr()
  assert cli_main(argv) == 2
  err = capsys.readouterr().err.strip()
  assert "\n" not in err and "Traceback" not in err, err
  for n in needles:
    assert n in err, (n, err)
  return err


# ------------------------------------------------------------------ 1. tracebacks that are now clean errors
def test_hidden_sizes_below_one_are_refused_before_anything_is_written(data_dir, tmp_path, capsys):
  run = tmp_path / "run"
  for field in ("value", "policy", "disc", "classifier"):
    _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, f"--{field}-hidden", "0"], capsys,
             f"--{field}-hidden 0", ">= 1")
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--value-hidden", "8", "-3"], capsys,
           "--value-hidden 8 -3")
  assert not run.exists()
  # An empty tuple is a single linear layer (networks.MLP): allowed.
  dataclasses.replace(DEFAULT, value_hidden=(), policy_hidden=(), disc_hidden=(), classifier_hidden=()).validate()


def test_train_out_through_a_file_is_refused(data_dir, tmp_path, capsys):
  somefile = tmp_path / "somefile"
  somefile.write_text("keep me")
  _refused(["train", "--data", str(data_dir), "--out", str(somefile / "run"), *TINY], capsys,
           "--out", f"{str(somefile)!r} is a file, not a folder")
  _refused(["train", "--data", str(data_dir), "--out", str(somefile), *TINY], capsys,
           f"--out {str(somefile)!r} is a file, not a folder")
  assert somefile.read_text() == "keep me"
  assert sorted(p.name for p in tmp_path.iterdir()) == ["somefile"]


def test_eval_out_that_is_a_file_is_refused_before_the_simulation(tmp_path, capsys, monkeypatch):
  """A hand-made run folder that `doi eval` would evaluate; the refusal must come before evaluate_run."""
  run = tmp_path / "run"
  run.mkdir()
  _refused(["eval", "--run", str(run)], capsys, f"{str(run)!r} is not a `doi train` run folder (no config.json")
  (run / "config.json").write_text(json.dumps({"config": {"fixed_sigma": []}, "dataset": {"env": None}}))
  _refused(["eval", "--run", str(run)], capsys, "ratios.npz: missing", "has not finished training")
  np.savez(run / "ratios.npz", epsilon=np.array([0.0, 1.0]), eta=np.ones((2, 2, 5)), eta_expert=np.ones(5),
           fixed_sigma=np.full(2, np.nan))

  def no_simulation(*a, **k):
    raise AssertionError("evaluate_run ran before --out was checked")
  from doi_jax.evaluation import command
  monkeypatch.setattr(command, "evaluate_run", no_simulation)
  out = tmp_path / "report.txt"
  out.write_text("keep me")
  before = _tree(tmp_path)
  _refused(["eval", "--run", str(run), "--out", str(out)], capsys, f"--out {str(out)!r} is a file, not a folder")
  _refused(["eval", "--run", str(run), "--out", str(out / "sub")], capsys,
           f"{str(out)!r} is a file, not a folder")
  assert _tree(tmp_path) == before


# ------------------------------------------------------------------ 2. early failures leave nothing behind
def test_early_failures_write_nothing_and_a_folder_without_checkpoint_is_fresh(data_dir, tmp_path, capsys):
  run = tmp_path / "run"
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--value-hidden", "0"], capsys,
           "--value-hidden 0")
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--value-lr", "nan"], capsys,
           "--value-lr nan")
  # A divergence in the pre-compute (before the first checkpoint) writes nothing either, and names the stage
  # that went non-finite first (the value net, not the BC that reads its NaN η_E).
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--value-lr", "1e30"], capsys,
           "non-finite expert_value/", "nothing was written")
  assert not run.exists()

  # A folder that is not empty and holds no `doi train` run (another command's outputs, a user's files) is refused
  # with nothing touched: a fresh run would remove its metrics.jsonl and ratios.npz.
  run.mkdir()
  (run / "metrics.jsonl").write_text("a DOMINO log\n")
  (run / "ratios.npz").write_text("precious")
  (run / "notes.txt").write_text("mine")
  before = _tree(run)
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY], capsys,
           f"--out {str(run)!r} is not empty (metrics.jsonl, notes.txt, ratios.npz)", "holds no doi train run")
  assert _tree(run) == before
  (run / "config.json").write_text(json.dumps({"iterations": 50}))  # another command's config.json
  before = _tree(run)
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY], capsys, "holds no doi train run")
  assert _tree(run) == before
  shutil.rmtree(run)

  # What the old code left behind after such a failure: config.json of another config and an empty checkpoints/
  # (plus, for good measure, a stale log). Such a folder holds no run: it trains afresh, config.json overwritten.
  run.mkdir()
  (run / "checkpoints").mkdir()
  (run / "config.json").write_text("{ not json")
  assert train.check_run_dir(run, {"config": {}, "dataset": {}}) is False
  (run / "config.json").write_text(json.dumps({"config": {"grad_steps": 99}, "dataset": {}}))
  (run / "metrics.jsonl").write_text(json.dumps({"outer_step": 7, "stale": True}) + "\n")
  assert train.check_run_dir(run, {"config": {}, "dataset": {}}) is False
  args = ["--data", str(data_dir), "--out", str(run), *TINY]
  _, _, name, cfg = train.parse_args(args)
  off, ex = dataset.load_pair(data_dir)
  out = train.fit(cfg, off, ex, run, config_name=name, data_dir=str(data_dir), stop_after=2, progress=False)
  assert out["stopped"] and out["outer_step"] == 2
  assert json.loads((run / "config.json").read_text())["config"]["grad_steps"] == 2
  assert [json.loads(l)["outer_step"] for l in (run / "metrics.jsonl").read_text().splitlines()] == [1, 2]

  # Once a step is checkpointed the folder holds the run: another config is refused, nothing touched ...
  before = _tree(run)
  _refused(["train", *args, "--grad-steps", "3"], capsys, "holds another run", "grad_steps: 2 in RUN, 3 now")
  assert _tree(run) == before
  # ... and the same command resumes it (the pre-compute is not redone) to the end.
  precompute = (run / "precompute.json").read_bytes()
  assert cli_main(["train", *args]) == 0
  assert (run / "precompute.json").read_bytes() == precompute
  assert [json.loads(l)["outer_step"] for l in (run / "metrics.jsonl").read_text().splitlines()] == [1, 2, 3, 4]
  assert (run / "ratios.npz").is_file()
  assert train.load_run(run).outer_step == 4

  # The run is its data too: other data of the same shape (another seed), or D_E given another way, is another run,
  # refused with nothing touched; the same data in another folder resume it, and the command it records says how
  # D_E was given.
  done = _tree(run)
  other = write_synthetic(tmp_path / "other", n_episodes=10, episode_length=30, seed=1)
  _refused(["train", "--data", str(other), "--out", str(run), *TINY], capsys, "holds another run",
           "dataset.fingerprint")
  assert cli_main(["train", *args, "--expert-share", "0.5"]) == 2  # stderr: the note on D_E, then the refusal
  err = capsys.readouterr().err.strip().splitlines()[-1]
  assert "holds another run" in err and "expert.share: None in RUN, 0.5 now" in err, err
  assert _tree(run) == done
  moved = Path(shutil.copytree(data_dir, tmp_path / "moved"))
  capsys.readouterr()
  assert cli_main(["train", "--data", str(moved), "--out", str(run), *TINY]) == 0
  out = capsys.readouterr().out
  assert f"wrote {run}/ratios.npz (2 sweep entries × 2 skills, outer step 4)" in out and f"doi eval --run {run}" in out
  share_run = tmp_path / "share"
  assert cli_main(["train", "--data", str(data_dir), "--out", str(share_run), *TINY, "--expert-share", "0.5"]) == 0
  from doi_jax.evaluation.inputs import train_command
  rec = json.loads((share_run / "config.json").read_text())
  assert rec["expert"]["share"] == 0.5 and rec["expert"]["path"] is None
  assert "--expert-share 0.5" in train_command(share_run, rec)

  # A run folder written before the data were fingerprinted (no dataset.fingerprint, no `expert`) still resumes.
  rec = json.loads((run / "config.json").read_text())
  del rec["dataset"]["fingerprint"], rec["expert"]
  (run / "config.json").write_text(json.dumps(rec))
  assert train.check_run_dir(run, train.run_record(cfg, off, name, str(data_dir), ex)) is True


# ------------------------------------------------------------------ 3. accepted though meaningless
@pytest.mark.parametrize("field, value, message", [
    ("epsilon", (0.0, math.inf), "--epsilon inf"),
    ("epsilon", (math.nan,), "--epsilon nan"),
    *[(f"{n}_lr", v, f"--{n}-lr") for n in ("value", "policy", "disc", "classifier", "mu")
      for v in (-1e-3, 0.0, math.nan, math.inf)],
    ("log_ratio_clip", -1.0, "--log-ratio-clip -1.0: must be a finite number > 0"),
    ("log_ratio_clip", 0.0, "--log-ratio-clip"),
    ("mu_clip", -1.0, "--mu-clip -1.0: must be a finite number > 0"),
    ("mu_clip", math.nan, "--mu-clip"),
    ("gp_warmup", 2.0, "--gp-warmup 2.0"),
    ("gp_warmup", -0.1, "--gp-warmup"),
    ("gp_warmup", math.nan, "--gp-warmup"),
    ("gp_weight", -1.0, "--gp-weight -1.0: must be a finite number >= 0"),
    ("gp_weight", math.inf, "--gp-weight inf"),
    ("gp_weight", math.nan, "--gp-weight nan"),
    ("disdain_scale", -1.0, "--disdain-scale -1.0: must be a finite number >= 0"),
    ("disdain_scale", math.inf, "--disdain-scale inf"),
    ("disc_reward_scale", -1.0, "--disc-reward-scale -1.0: must be a finite number >= 0"),
    ("disc_reward_scale", math.nan, "--disc-reward-scale nan"),
    ("mu_init", math.nan, "--mu-init nan"),
])
def test_meaningless_values_are_refused_by_validate(field, value, message):
  with pytest.raises(UserError) as e:
    dataclasses.replace(DEFAULT, **{field: value}).validate()
  assert message in str(e.value)


def test_meaningful_edge_values_are_accepted():
  dataclasses.replace(DEFAULT, gp_warmup=0.0, gp_weight=0.0, disdain_scale=0.0, disc_reward_scale=0.0).validate()
  dataclasses.replace(DEFAULT, gp_warmup=1.0, epsilon=(0.0, 1e6), mu_clip=1e-3, log_ratio_clip=1e-3).validate()


def test_meaningless_options_are_refused_on_the_command_line_before_anything_is_written(data_dir, tmp_path, capsys):
  run = tmp_path / "run"
  for opt, value in (("--epsilon", "inf"), ("--policy-lr", "-1"), ("--log-ratio-clip", "-1"), ("--mu-clip", "-1"),
                     ("--gp-warmup", "2"), ("--gp-weight", "nan"), ("--disdain-scale", "-1"),
                     ("--disc-reward-scale", "inf")):
    _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, opt, value], capsys, opt)
  assert not run.exists()


def test_batch_larger_than_the_dataset_is_refused_before_anything_is_written(data_dir, tmp_path, capsys):
  run = tmp_path / "run"
  n = dataset.load_offline(data_dir / "offline.hdf5").num_rows
  _refused(["train", "--data", str(data_dir), "--out", str(run), *TINY, "--batch-size", str(n + 1)], capsys,
           f"--batch-size {n + 1}", f"{n} rows", "offline.hdf5")
  off, ex = dataset.load_pair(data_dir)
  with pytest.raises(UserError, match="--batch-size"):
    train.fit(dataclasses.replace(DEFAULT, batch_size=n + 1), off, ex, run, progress=False)
  assert not run.exists()


# ------------------------------------------------------------------ integer arrays where the format says float32
def _copy_with(src: Path, dst: Path, key: str, value: np.ndarray) -> None:
  with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
    for k in f:
      f.copy(k, g)
    for k, v in f.attrs.items():
      g.attrs[k] = v
    del g[key]
    g[key] = value


@pytest.mark.parametrize("key", ["observations", "next_observations", "actions"])
def test_integer_arrays_in_the_offline_file_are_refused(data_dir, tmp_path, capsys, key):
  bad = tmp_path / "data"
  bad.mkdir()
  (bad / "expert.hdf5").write_bytes((data_dir / "expert.hdf5").read_bytes())
  with h5py.File(data_dir / "offline.hdf5", "r") as f:
    ints = np.rint(f[key][()]).astype(np.int64)  # actions: -1, 0, 1 (within [-1, 1])
  _copy_with(data_dir / "offline.hdf5", bad / "offline.hdf5", key, ints)
  with pytest.raises(UserError, match=rf"offline\.hdf5: '{key}' has dtype int64, expected floating point"):
    dataset.load_offline(bad / "offline.hdf5")
  run = tmp_path / "run"
  _refused(["train", "--data", str(bad), "--out", str(run), *TINY], capsys, "offline.hdf5", f"'{key}'", "int64")
  assert not run.exists()


def test_integer_observations_in_the_expert_file_are_refused(data_dir, tmp_path):
  bad = tmp_path / "expert.hdf5"
  with h5py.File(data_dir / "expert.hdf5", "r") as f:
    ints = np.rint(f["observations"][()]).astype(np.int32)
  _copy_with(data_dir / "expert.hdf5", bad, "observations", ints)
  off = dataset.load_offline(data_dir / "offline.hdf5")
  with pytest.raises(UserError, match=r"expert\.hdf5: 'observations' has dtype int32, expected floating point"):
    dataset.load_expert(bad, off)


@pytest.mark.parametrize("value, message", [(99, "is 99; this doi-jax reads format_version 1 (the file was written "
                                                  "by a newer doi-jax)"),
                                            ("one", "is 'one'; expected the integer 1"), (0, "is 0; this doi-jax")])
def test_a_format_version_this_reader_does_not_know_is_refused(data_dir, tmp_path, capsys, value, message):
  for name in ("offline.hdf5", "expert.hdf5"):
    bad = tmp_path / name.split(".")[0]
    shutil.copytree(data_dir, bad)
    with h5py.File(bad / name, "a") as f:
      f.attrs["format_version"] = value
    run = tmp_path / "run"
    _refused(["train", "--data", str(bad), "--out", str(run), *TINY], capsys, f"{name}: attribute 'format_version' "
             + message)
    assert not run.exists()
