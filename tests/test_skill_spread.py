"""experiments/skill_spread.py: the skills' spread once the ones that fall are left out, from an eval.json."""

import json

import numpy as np
import pytest

from repo_scripts import load_script

spread_script = load_script("experiments/skill_spread.py")


def _skill(psi, height, fall):
  return {"psi": psi, "base_height": {"mean": height}, "fall_rate": {"mean": fall}}


def _eval():
  return {"epsilon": [0.0, 4.0], "online": {"skills": [
      [_skill([1.0, 0.0], 1.00, 0.0), _skill([1.0, 0.0], 1.00, 0.0), _skill([1.0, 0.0], 1.00, 0.0)],
      [_skill([3.0, 0.0], 1.02, 0.0), _skill([0.0, 4.0], 1.00, 0.03), _skill([-50.0, 0.0], 1.10, 0.4)]],
      "psi_features": {"from": "info['phi']", "names": ["rootx_vel", "rootz_vel"]}}}


def test_falling_skills_are_left_out_of_the_spread(tmp_path, capsys):
  rows = spread_script.spread(_eval(), max_fall_rate=0.05)
  assert [r["kept"] for r in rows] == [[0, 1, 2], [0, 1]] and rows[1]["fallen"] == [2]
  assert rows[0]["psi_distance"] == 0.0 and rows[1]["psi_distance"] == pytest.approx(5.0)  # ‖(3, -4)‖
  assert rows[1]["height_range_m"] == pytest.approx(0.02) and rows[1]["psi0_range"] == pytest.approx(3.0)
  every = spread_script.spread(_eval(), max_fall_rate=1.0)[1]  # nothing left out: the fallen skill dominates
  assert every["kept"] == [0, 1, 2] and every["psi_distance"] > 30
  none = spread_script.spread(_eval(), max_fall_rate=0.0)[1]
  assert none["kept"] == [0] and none["psi_distance"] is None and none["height_range_m"] == 0.0
  path = tmp_path / "eval.json"
  path.write_text(json.dumps(_eval()))
  assert spread_script.main([str(path), "--json", str(tmp_path / "out.json")]) == 0
  out = capsys.readouterr().out
  assert "| ε=4 | 0, 1 | 2 | 5.0 | 20.0 | 3.0 |" in out and "ψ[0] (rootx_vel) range" in out
  assert np.isclose(json.loads((tmp_path / "out.json").read_text())["rows"][1]["psi_distance"], 5.0)


def test_bad_input_names_the_file_or_option(tmp_path, capsys):
  assert spread_script.main([str(tmp_path / "missing.json")]) == 2
  assert "missing.json: cannot read it as JSON" in capsys.readouterr().err
  (tmp_path / "offline_only.json").write_text(json.dumps({"online": None}))
  assert spread_script.main([str(tmp_path / "offline_only.json")]) == 2
  assert "offline_only.json: no online results" in capsys.readouterr().err
  (tmp_path / "broken.json").write_text(json.dumps({"online": {"skills": [[{"psi": [1.0]}]]}}))
  assert spread_script.main([str(tmp_path / "broken.json")]) == 2
  assert "not a doi eval eval.json (missing field 'fall_rate')" in capsys.readouterr().err
  assert spread_script.main([str(tmp_path / "offline_only.json"), "--max-fall-rate", "2"]) == 2
  assert "--max-fall-rate must be in [0, 1]" in capsys.readouterr().err
