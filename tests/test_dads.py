"""off-DADS (`doi dads`): the skill dynamics' density and reward, the importance weights, SAC's target, the trainer
(jit = no jit, resume = uninterrupted), and the claim of the method on the point mass: trained skills spread and are
predictable enough that MPC over them reaches goals, where untrained skills or skills trained without the intrinsic
reward do not."""

from __future__ import annotations

import json
import math

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from doi_jax import cli
from doi_jax.dads import config, losses, networks, planner, trainer
from doi_jax.errors import UserError


class _Fixed(nn.Module):
  """A skill dynamics of chosen behaviour: component means = scale · skill (a one-component mixture)."""
  scale: float

  @nn.compact
  def __call__(self, s, skill):
    self.param("unused", nn.initializers.zeros, (1,))
    return jnp.zeros(s.shape[:-1] + (1,)), (self.scale * skill)[..., None, :]


def _norm(size, mean=0.0, std=1.0):
  n = losses.init_dynamics_norm(size)
  delta = n.delta.replace(mean=jnp.full((size,), mean), std=jnp.full((size,), std))
  return n.replace(delta=delta)


def test_skill_dynamics_density_is_the_mixture_of_unit_gaussians_in_normalised_units():
  rng = np.random.default_rng(0)
  model = networks.SkillDynamics((8,), 3, 2)
  params = model.init(jax.random.PRNGKey(0), jnp.zeros((1, 2)), jnp.zeros((1, 2)))
  norm = _norm(2, mean=0.3, std=2.0)
  s, z, s_next = (jnp.asarray(rng.normal(size=(5, 2)), jnp.float32) for _ in range(3))
  got = np.asarray(losses.dynamics_log_prob(model, params, norm, s, z, s_next))
  logits, means = (np.asarray(x, np.float64) for x in model.apply(params, s, z))  # norm.s is the identity
  y = (np.asarray(s_next - s) - 0.3) / 2.0
  w = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
  dens = (w * np.exp(-0.5 * ((y[:, None] - means) ** 2).sum(-1)) / (2 * np.pi)).sum(-1) / 4.0  # 1/σ² Jacobian
  np.testing.assert_allclose(got, np.log(dens), rtol=1e-5, atol=1e-5)


def test_intrinsic_reward_is_log_L_plus_1_for_distinct_skills_and_0_for_indistinguishable_ones():
  L, B = 7, 6
  prior = trainer.draw_skills(jax.random.PRNGKey(1), (L,), 2)
  z = trainer.draw_skills(jax.random.PRNGKey(2), (B,), 2)
  s = jnp.zeros((B, 2))
  norm = _norm(2)
  sharp = _Fixed(scale=60.0)   # every skill predicts its own Δs far from every other skill's
  p = sharp.init(jax.random.PRNGKey(0), s, z)
  r = losses.intrinsic_reward(sharp, p, norm, s, z, s + 60.0 * z, prior)
  np.testing.assert_allclose(np.asarray(r), math.log(L + 1), atol=1e-4)
  blind = _Fixed(scale=0.0)    # the dynamics ignores the skill
  r0 = losses.intrinsic_reward(blind, p, norm, s, z, s + 0.5, prior)
  np.testing.assert_allclose(np.asarray(r0), 0.0, atol=1e-6)
  # in between, the reward is the log-ratio of eq. 6 computed directly
  mid = _Fixed(scale=1.0)
  r1 = np.asarray(losses.intrinsic_reward(mid, p, norm, s, z, s + z, prior))
  lq = lambda zz: -0.5 * np.sum((np.asarray(z) - zz) ** 2, -1)
  denom = np.log((np.exp(lq(np.asarray(z))) + sum(np.exp(lq(np.asarray(pz))) for pz in prior)) / (L + 1))
  np.testing.assert_allclose(r1, lq(np.asarray(z)) - denom, rtol=1e-5, atol=1e-5)


def test_importance_weights_are_clipped_normalised_and_off_when_clip_is_one():
  now = jnp.log(jnp.asarray([1.0, 2.0, 100.0, 0.001]))
  w = np.asarray(losses.importance_weights(now, jnp.zeros(4), clip=10.0))
  raw = np.asarray([1.0, 2.0, 10.0, 0.1])
  np.testing.assert_allclose(w, raw / raw.mean(), rtol=1e-6)
  np.testing.assert_array_equal(np.asarray(losses.importance_weights(now, jnp.zeros(4), clip=1.0)), np.ones(4))
  assert float(losses.effective_sample_size(jnp.ones(8))) == pytest.approx(1.0)
  assert float(losses.effective_sample_size(jnp.asarray([1.0] + [0.0] * 7))) == pytest.approx(1 / 8)


def test_sac_target_does_not_bootstrap_from_terminal_transitions():
  actor, critic = networks.Actor((8,), 2), networks.TwinCritic((8,))
  obs, z, a = jnp.ones((4, 3)), jnp.zeros((4, 2)), jnp.zeros((4, 2))
  pa = actor.init(jax.random.PRNGKey(0), obs, z)
  pc = critic.init(jax.random.PRNGKey(1), obs, z, a)
  other = critic.init(jax.random.PRNGKey(2), obs, z, a)
  batch = dict(obs=obs, next_obs=2 * obs, skill=z, action=a, reward=jnp.arange(4.0), terminal=jnp.ones(4))
  key = jax.random.PRNGKey(3)
  l1, _ = losses.critic_loss(pc, pc, pa, actor, critic, batch, 0.1, 0.99, key)
  l2, _ = losses.critic_loss(pc, other, pa, actor, critic, batch, 0.1, 0.99, key)
  assert float(l1) == pytest.approx(float(l2))                # terminal: the target critic does not matter
  q = np.asarray(critic.apply(pc, obs, z, a))
  assert float(l1) == pytest.approx(0.5 * np.mean(((q - np.arange(4.0)) ** 2).sum(0)), rel=1e-5)
  l3, _ = losses.critic_loss(pc, other, pa, actor, critic, dict(batch, terminal=jnp.zeros(4)), 0.1, 0.99, key)
  assert float(l3) != pytest.approx(float(l1))                # not terminal: it does


def test_an_iteration_is_the_same_under_jit_and_without_and_fills_the_buffer():
  cfg = config.NAMED["smoke"]
  tr = trainer.Trainer(trainer.make_env(cfg), cfg)
  state = tr.init(jax.random.PRNGKey(0))
  state = state.replace(iteration=jnp.asarray(cfg.warmup_iterations, jnp.int32))  # past the warm-up: everything runs
  jitted, m_jit = jax.jit(tr.iteration)(state)
  with jax.disable_jit():
    plain, m_plain = tr.iteration(state)
  chex.assert_trees_all_close(jitted, plain, atol=1e-4, rtol=1e-4)
  assert all(np.isfinite(float(v)) for v in m_jit.values())
  n = cfg.num_envs * cfg.steps_per_iteration
  assert int(tr.buffer.size(jitted.buffer)) == n
  chex.assert_shape(jitted.env.skill, (cfg.num_envs, cfg.skill_dim))
  assert np.all(np.abs(np.asarray(jitted.env.skill)) <= 1.0)


def test_warmup_iterations_only_collect():
  cfg = config.NAMED["smoke"]
  tr = trainer.Trainer(trainer.make_env(cfg), cfg)
  state = tr.init(jax.random.PRNGKey(0))
  new, m = jax.jit(tr.iteration)(state)
  chex.assert_trees_all_equal(new.actor.params, state.actor.params)
  chex.assert_trees_all_equal(new.dynamics.params, state.dynamics.params)
  assert np.isnan(float(m["critic_loss"])) and int(new.iteration) == 1


def _events(path):
  """The events of a TensorBoard event file (TFRecord framing: length, crc, data, crc)."""
  import struct

  from tensorboardX.proto.event_pb2 import Event
  data, i = path.read_bytes(), 0
  while i < len(data):
    (n,) = struct.unpack("<Q", data[i:i + 8])
    yield Event.FromString(data[i + 12:i + 12 + n])
    i += 12 + n + 4


def _params(run):
  return jax.device_get(trainer.load(run).params)


def test_a_resumed_run_ends_as_an_uninterrupted_one_and_a_changed_config_is_refused(tmp_path):
  cfg = config.NAMED["smoke"]
  trainer.train(cfg, tmp_path / "a", progress=False)
  with pytest.raises(KeyboardInterrupt):
    trainer.train(cfg, tmp_path / "b", progress=False, stop_after=2)
  assert not (tmp_path / "b" / "done.json").exists()
  trainer.train(cfg, tmp_path / "b", progress=False)
  chex.assert_trees_all_equal(_params(tmp_path / "a"), _params(tmp_path / "b"))
  logs = [[json.loads(x)["iteration"] for x in open(tmp_path / r / "metrics.jsonl")] for r in "ab"]
  assert logs[0] == logs[1]
  # the resumed session's event file tells TensorBoard to hide earlier events after the checkpoint (step 2)
  starts = [[e.step for e in _events(f) if e.HasField("session_log")] for f in sorted((tmp_path / "b" / "tb").iterdir())]
  assert sorted(starts) == [[0], [3]]
  import dataclasses
  with pytest.raises(UserError, match="seed: 0 in .* 1 now"):
    trainer.train(dataclasses.replace(cfg, seed=1), tmp_path / "b", progress=False)
  # stopped by a time limit: a finished-looking folder that says where it stopped, and that training again continues
  c = tmp_path / "c"
  early = trainer.train(cfg, c, progress=False, max_seconds=1e-6)
  assert early["stopped_by"] == "max_seconds" and 0 < early["iterations"] < cfg.num_iterations
  assert json.loads((c / "done.json").read_text()) == json.loads(json.dumps(early))
  assert trainer.load(c).params is not None            # the policy so far is usable (eval, plan)
  import shutil
  d = tmp_path / "d"                                    # a copy of the stopped run without its checkpoint
  shutil.copytree(c, d, ignore=shutil.ignore_patterns("checkpoints"))
  with pytest.raises(UserError, match="holds no checkpoint to continue from"):
    trainer.train(cfg, d, progress=False)
  assert json.loads((d / "done.json").read_text())["iterations"] == early["iterations"]
  final = trainer.train(cfg, c, progress=False)
  assert final["iterations"] == cfg.num_iterations and final["train_s"] >= early["train_s"]
  assert "stopped_by" not in json.loads((c / "done.json").read_text())
  chex.assert_trees_all_equal(_params(tmp_path / "a"), _params(c))


def test_bad_input_is_refused_with_the_option_named(tmp_path, capsys):
  import dataclasses
  cfg = config.NAMED["smoke"]
  with pytest.raises(UserError, match="dads.skill_space index 5 is out of range: env 'point2d' has 2"):
    trainer.Trainer(trainer.make_env(cfg), dataclasses.replace(cfg, skill_space=(0, 5)))
  with pytest.raises(UserError, match="dads.buffer_size=10 is smaller than one iteration"):
    trainer.validate(dataclasses.replace(cfg, buffer_size=10))
  assert cli.main(["dads", "train", "--config", "smoke"]) == 2
  assert "--out DIR is required" in capsys.readouterr().err
  assert cli.main(["dads", "fly"]) == 2
  assert "unknown sub-command 'fly'" in capsys.readouterr().err
  assert cli.main(["dads", "plan", "--run", str(tmp_path)]) == 2
  assert "no config.json" in capsys.readouterr().err
  (tmp_path / "file").write_text("x")
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(tmp_path / "file")]) == 2
  assert "not a folder" in capsys.readouterr().err and (tmp_path / "file").read_text() == "x"


@pytest.fixture(scope="module")
def point_runs(tmp_path_factory):
  """The point mass, 60 iterations (≈ 30 s): with the intrinsic reward, and the same without it (reward_scale 0)."""
  root = tmp_path_factory.mktemp("dads")
  common = ["--num-iterations", "60", "--hidden-sizes", "64", "64", "--dynamics-hidden", "64", "64",
            "--checkpoint-every", "60", "--no-progress"]
  runs = {}
  for name, extra in (("dads", []), ("no_reward", ["--reward-scale", "0"])):
    assert cli.main(["dads", "train", "--out", str(root / name), *common, *extra]) == 0
    assert cli.main(["dads", "plan", "--run", str(root / name)]) == 0
    runs[name] = root / name
  return runs


@pytest.mark.slow
def test_trained_skills_spread_are_predictable_and_mpc_over_them_reaches_goals(point_runs):
  ev = json.loads((point_runs["dads"] / "eval.json").read_text())
  plan = json.loads((point_runs["dads"] / "plan.json").read_text())
  assert ev["spread"] > 4 * ev["spread_random_actions"]
  assert ev["prediction_error"]["explained"] > 0.2
  assert plan["planned"]["final_distance"] < 1.5                      # the goals are 3 m away
  assert plan["planned"]["final_distance"] < 0.4 * plan["prior_skills"]["final_distance"]
  for f in ("skills.png", "plan.png"):
    assert (point_runs["dads"] / f).stat().st_size > 10_000
  # the videos show the evaluated episodes: one clip per skill of T + 1 frames, the point where the episode ended
  from doi_jax import video
  run = point_runs["dads"]
  assert ev["videos"] == [f"videos/skill{k}.mp4" for k in range(9)] + ["videos/all_skills.mp4"]
  assert video.count_frames(run / ev["videos"][0]) == 101
  import warnings

  import imageio.v2 as imageio
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)  # imageio starts ffmpeg
    reader = imageio.get_reader(run / ev["videos"][0])
    try:
      last = np.asarray(reader.get_data(100), np.int32)
    finally:
      reader.close()
  red = (last[..., 0] > 150) & (last[..., 1] < 120) & (last[..., 2] < 100)
  rows, cols = np.nonzero(red)
  end = ev["skills"][0]["final_mean"]                 # skill 0 is z = (1, 0)
  side = 240 - 8                                       # envs.point.render_frames' view of ±12 m
  assert abs((cols.mean() - (320 - side) / 2) / side * 24 - 12 - end[0]) < 1.0
  assert abs(12 - (rows.mean() - 4) / side * 24 - end[1]) < 1.0
  assert plan["video"] == "plan.mp4" and video.count_frames(run / "plan.mp4") == 101


@pytest.mark.slow
def test_without_the_intrinsic_reward_the_skills_do_not_reach_goals(point_runs):
  """The negative control: the same training with reward_scale 0 (SAC on entropy alone) gives skills that MPC cannot
  steer, so the goal-reaching above comes from the reward of DADS eq. 6."""
  plan = json.loads((point_runs["no_reward"] / "plan.json").read_text())
  good = json.loads((point_runs["dads"] / "plan.json").read_text())
  assert plan["planned"]["final_distance"] > 2 * good["planned"]["final_distance"]


def test_planner_scores_sequences_by_the_chained_prediction():
  """With a skill dynamics of known behaviour (Δs = scale · z), the planner's predicted return and its choice of
  skill are the analytic ones."""
  cfg = config.NAMED["smoke"]

  class Known:
    def __init__(self):
      self.cfg = cfg

    def predict(self, s, z):
      return s + 0.1 * z

  goal = jnp.asarray([1.0, 0.0])
  plans = jnp.asarray([[[1.0, 0.0]], [[-1.0, 0.0]], [[0.0, 0.0]]])
  ret = np.asarray(planner.predicted_return(Known(), jnp.zeros(2), plans, goal, 5))
  steps = np.arange(1, 6)
  np.testing.assert_allclose(ret, [-np.sum(1 - 0.1 * steps), -np.sum(1 + 0.1 * steps), -5.0], rtol=1e-5)
  mean, _ = planner.refine(Known(), config.PlanConfig(candidates=64, refine_steps=5, primitive_steps=5),
                           jnp.zeros(2), goal, jnp.zeros((1, 2)), jax.random.PRNGKey(0))
  assert float(mean[0, 0]) > 0.5 and abs(float(mean[0, 1])) < 0.3    # toward the goal


@pytest.mark.slow
def test_one_iteration_on_an_mjx_robot_with_a_one_dimensional_skill_space():
  """halfcheetah: skills on the x coordinate (qpos 0), 3-D skills (the prior-draw evaluation grid)."""
  import dataclasses
  cfg = dataclasses.replace(config.NAMED["smoke"], env="halfcheetah", skill_space=(0,), skill_dim=3, num_envs=2,
                            steps_per_iteration=2, warmup_iterations=0, dynamics_batch=4, sac_batch=4)
  tr = trainer.Trainer(trainer.make_env(cfg), cfg)
  state, m = jax.jit(tr.iteration)(tr.init(jax.random.PRNGKey(0)))
  assert all(np.isfinite(float(v)) for v in m.values())
  chex.assert_shape(tr.skill_state(state.env.state), (2, 1))


def test_on_policy_transitions_get_weight_one_even_where_tanh_saturates():
  """The behaviour log-probability is stored with the pre-squash sample u, so the current policy's own samples get
  π/β = 1 exactly, also where tanh(u) rounds to ±1 (|u| ≳ 9, where atanh of the action cannot give u back)."""
  actor = networks.Actor((8,), 2)
  obs, z = jnp.ones((64, 3)), jnp.zeros((64, 2))
  p = actor.init(jax.random.PRNGKey(0), obs, z)
  p = jax.tree.map(lambda x: x * 3.0, p)          # wide and large: many saturated samples
  u, logp = networks.sample_pre_tanh(actor, p, obs, z, jax.random.PRNGKey(1))
  assert np.any(np.abs(np.asarray(jnp.tanh(u))) == 1.0)
  now = networks.pre_tanh_log_prob(actor, p, obs, z, u)
  np.testing.assert_allclose(np.asarray(losses.importance_weights(now, logp, 10.0)), 1.0, rtol=1e-5)


def test_env_kwargs_reach_the_env_and_bad_ones_are_named():
  import dataclasses
  cfg = config.NAMED["smoke"]
  env = trainer.make_env(dataclasses.replace(cfg, env_kwargs='{"bound": 2.0}'))
  assert env.config.bound == 2.0 and env.config.episode_length == cfg.episode_length
  with pytest.raises(UserError, match="dads.env_kwargs: not valid JSON"):
    trainer.make_env(dataclasses.replace(cfg, env_kwargs="{bound: 2}"))
  with pytest.raises(UserError, match="unknown config field"):
    trainer.make_env(dataclasses.replace(cfg, env_kwargs='{"wall": 2}'))


def test_force_checks_everything_before_deleting_and_nonsense_values_are_refused(tmp_path, capsys):
  run = tmp_path / "run"
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--no-progress"]) == 0
  capsys.readouterr()
  kept = sorted(p.name for p in run.iterdir())
  for bad, says in ((["--env", "nosuchenv"], "unknown env 'nosuchenv'"),
                    (["--skill-space", "7"], "dads.skill_space index 7 is out of range"),
                    (["--env-kwargs", '{"nosuch": 1}'], "unknown config field"),
                    (["--env-kwargs", '{"step_size": "abc"}'], "dads.env_kwargs"),
                    (["--hidden-sizes", "0"], "dads.hidden_sizes: every layer needs >= 1 unit"),
                    (["--learning-rate", "nan"], "dads.learning_rate must be a finite number > 0"),
                    (["--alpha", "-1"], "dads.alpha must be a finite number > 0"),
                    (["--is-clip", "0.5"], "dads.is_clip must be a finite number >= 1"),
                    (["--reward-scale", "nan"], "dads.reward_scale"),
                    (["--warmup-iterations", "100"], "leaves no training iteration")):
    assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--force", *bad]) == 2, bad
    assert says in capsys.readouterr().err, bad
    assert sorted(p.name for p in run.iterdir()) == kept, bad
  for bad, says in ((["--goal", "1", "2", "3"], "do not make whole goals"),
                    (["--goal", "1e30", "1"], "magnitude <= 1e6"),
                    (["--mppi-gamma", "nan"], "--mppi-gamma must be a finite number"),
                    (["--success-radius", "nan"], "--success-radius"),
                    (["--primitive-steps", "50"], "longer than the run's episodes")):
    assert cli.main(["dads", "plan", "--run", str(run), *bad]) == 2, bad
    assert says in capsys.readouterr().err, bad
  assert not (run / "plan.json").exists()


def test_a_run_killed_after_its_policy_was_saved_finishes_and_a_one_dimensional_skill_space_plans(tmp_path):
  run = tmp_path / "run"
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--skill-space", "0", "--skill-dim", "1",
                   "--no-progress"]) == 0
  (run / "done.json").unlink()            # as if killed between the policy's save and done.json
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--skill-space", "0", "--skill-dim", "1",
                   "--no-progress"]) == 0
  assert (run / "done.json").exists()
  assert cli.main(["dads", "plan", "--run", str(run), "--goal", "1.5", "--primitive-steps", "5"]) == 0
  rec = json.loads((run / "plan.json").read_text())
  assert rec["goals"] == [[1.5]] and (run / "plan.png").stat().st_size > 5000
  assert rec["video"] == "plan.mp4" and rec["notes"] == [] and rec["iterations"] == 6   # the goal drawn as a line
  # a run made before a config field existed resumes / is recognised (the field counts as its default)
  cfg = json.loads((run / "config.json").read_text())
  del cfg["config"]["env_kwargs"]
  (run / "config.json").write_text(json.dumps(cfg))
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--skill-space", "0", "--skill-dim", "1",
                   "--no-progress"]) == 0


def test_force_leaves_another_commands_run_alone(tmp_path, capsys):
  """A DOI run folder (config.json of `doi train`) is not a `doi dads` run: --force refuses to touch it."""
  run = tmp_path / "doi_run"
  (run / "checkpoints" / "100").mkdir(parents=True)
  (run / "config.json").write_text(json.dumps({"command": "doi train", "config": {"outer_steps": 100}}))
  (run / "eval.json").write_text("{}")
  before = sorted(str(p.relative_to(run)) for p in run.rglob("*"))
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--force"]) == 2
  assert "holds the run of another command" in capsys.readouterr().err
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run)]) == 2
  assert "holds the run of another command" in capsys.readouterr().err
  assert sorted(str(p.relative_to(run)) for p in run.rglob("*")) == before


def test_default_goals_of_a_one_dimensional_skill_space_are_goal_distance_away():
  from doi_jax.dads import cli as dads_cli
  g = dads_cli.goals_of(dads_cli.PlanCommand(run="x", cfg=config.PlanConfig(goals=4, goal_distance=2.0)), 1)
  np.testing.assert_array_equal(g[:, 0], [2.0, -2.0, 2.0, -2.0])
  g2 = dads_cli.goals_of(dads_cli.PlanCommand(run="x", cfg=config.PlanConfig(goals=4, goal_distance=2.0)), 2)
  np.testing.assert_allclose(np.linalg.norm(g2, axis=1), 2.0, rtol=1e-6)


def test_ctrl_c_waits_for_the_block_and_an_ignored_sigint_stays_ignored():
  import os
  import signal
  from doi_jax import runs
  done = []
  # Python's own Ctrl-C handler, also where the tests run as a background job (which starts with SIGINT ignored)
  previous = signal.signal(signal.SIGINT, signal.default_int_handler)
  try:
    with pytest.raises(KeyboardInterrupt):
      with runs.deferred_interrupt():
        os.kill(os.getpid(), signal.SIGINT)
        done.append(True)                   # the block finishes first
    assert done == [True]
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with runs.deferred_interrupt():
      os.kill(os.getpid(), signal.SIGINT)   # ignored, as for a background job: nothing is raised
  finally:
    signal.signal(signal.SIGINT, previous)


def test_point_frames_put_the_point_where_qpos_says_and_need_no_opengl():
  from envs.point import render_frames
  q = np.array([[0.0, 0.0], [6.0, 0.0], [-6.0, 6.0]])
  f = render_frames(q, height=120, width=160, bound=12.0)
  chex.assert_shape(f, (3, 120, 160, 3))
  side = 120 - 8
  for t, (x, y) in enumerate(q):
    red = (f[t, ..., 0] > 200) & (f[t, ..., 1] < 100)
    rows, cols = np.nonzero(red)
    np.testing.assert_allclose([cols.mean(), rows.mean()],
                               [(160 - side) / 2 + (x + 12) / 24 * side, 4 + (12 - y) / 24 * side], atol=1.0)
  assert not np.array_equal(f[1], f[2])
  with pytest.raises(ValueError, match="qpos must be \\[T, 2\\]"):
    render_frames(np.zeros((4, 3)))
  g = render_frames(q[:1], height=120, width=160, goal=(6.0, 6.0), goal_radius=1.0)[0]
  rows, cols = np.nonzero((g[..., 1] > 120) & (g[..., 0] < 60) & (g[..., 2] < 60))   # the green cross
  np.testing.assert_allclose([cols.mean(), rows.mean()],
                             [(160 - side) / 2 + 18 / 24 * side, 4 + 6 / 24 * side], atol=1.5)
  line = render_frames(q[:1], height=120, width=160, goal=(-6.0, np.nan))[0]           # a goal on the x axis only
  rows, cols = np.nonzero((line[..., 1] > 120) & (line[..., 0] < 60) & (line[..., 2] < 60))
  assert abs(cols.mean() - ((160 - side) / 2 + 6 / 24 * side)) < 1.5 and rows.max() - rows.min() > side - 4


def test_video_frames_are_every_stride_th_step_and_the_last():
  from doi_jax.dads.evaluate import frame_steps
  np.testing.assert_array_equal(frame_steps(101, 7), [0, 7, 14, 21, 28, 35, 42, 49, 56, 63, 70, 77, 84, 91, 98, 100])
  np.testing.assert_array_equal(frame_steps(101, 2), np.arange(0, 101, 2))
  np.testing.assert_array_equal(frame_steps(21, 200), [0, 20])


def test_video_grid_tiles_rows_and_pads_the_last():
  from doi_jax import video
  clips = [np.full((2, 4, 5, 3), k, np.uint8) for k in range(5)]
  g = video.grid(clips, 3, gap=1)
  chex.assert_shape(g, (2, 2 * 4 + 1, 3 * 5 + 2, 3))
  assert g[0, 0, 0, 0] == 0 and g[0, 0, 6, 0] == 1 and g[0, 5, 6, 0] == 4
  assert g[0, 5, 12, 0] == 255                          # the empty cell of the last row
  np.testing.assert_array_equal(video.grid(clips[:2], 3, gap=1), video.tile(clips[:2], gap=1))


def test_a_failed_video_keeps_the_numbers_and_an_interrupted_eval_keeps_the_earlier_outputs(tmp_path, monkeypatch, capsys):
  from doi_jax.dads import cli as dcli
  from doi_jax.dads import evaluate
  run = tmp_path / "run"
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(run), "--no-progress",
                   "--video-format", "gif", "--render-height", "32", "--render-width", "32"]) == 0
  assert len(list((run / "videos").iterdir())) == 10

  def half_then_fail(skills, zs, qpos, folder, *a, **k):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "skill0.gif").write_bytes(b"half")
    raise RuntimeError("no OpenGL backend for MuJoCo rendering: install libosmesa6")
  monkeypatch.setattr(evaluate, "make_videos", half_then_fail)
  assert cli.main(["dads", "eval", "--run", str(run)]) == 0
  rec = json.loads((run / "eval.json").read_text())
  assert rec["videos"] == [] and "libosmesa6" in rec["notes"][0] and "spread" in rec
  assert not (run / "videos").exists()    # the earlier videos showed the earlier rollouts, not these numbers
  assert not (run / dcli.EVAL_STAGE).exists()
  monkeypatch.undo()
  # Ctrl-C while the videos are written: the figure, the videos and eval.json stay those of the earlier call
  assert cli.main(["dads", "eval", "--run", str(run), "--video-format", "gif", "--render-height", "32",
                   "--render-width", "32"]) == 0
  before = {p.relative_to(run): p.read_bytes() for p in run.rglob("*")
            if p.is_file() and (p.parent.name == "videos" or p.name in ("skills.png", "eval.json"))}

  def interrupted(skills, zs, qpos, folder, *a, **k):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "skill0.gif").write_bytes(b"half")
    raise KeyboardInterrupt
  monkeypatch.setattr(evaluate, "make_videos", interrupted)
  assert cli.main(["dads", "eval", "--run", str(run), "--skills", "3", "--seed", "4"]) == 130
  after = {p.relative_to(run): p.read_bytes() for p in run.rglob("*")
           if p.is_file() and (p.parent.name == "videos" or p.name in ("skills.png", "eval.json"))}
  assert after == before and not (run / dcli.EVAL_STAGE).exists()
  monkeypatch.undo()
  # --no-video: the earlier videos go with the earlier numbers (they would show other skills)
  assert cli.main(["dads", "eval", "--run", str(run), "--skills", "3", "--no-video"]) == 0
  assert not (run / "videos").exists() and json.loads((run / "eval.json").read_text())["videos"] == []
  assert cli.main(["dads", "plan", "--run", str(run), "--goals", "2", "--video-format", "gif", "--render-height",
                   "32", "--render-width", "32"]) == 0
  assert (run / "plan.gif").exists()
  assert cli.main(["dads", "plan", "--run", str(run), "--goals", "2", "--no-video"]) == 0
  assert not (run / "plan.gif").exists() and json.loads((run / "plan.json").read_text())["video"] is None
  for bad, says in ((["--video-stride", "0"], "--video-stride must be >= 1"),
                    (["--render-height", "8"], "--render-height and --render-width")):
    assert cli.main(["dads", "eval", "--run", str(run), *bad]) == 2
    assert says in capsys.readouterr().err
  assert cli.main(["dads", "train", "--config", "smoke", "--out", str(tmp_path / "new"), "--max-seconds", "-1"]) == 2
  assert "--max-seconds must be a number > 0" in capsys.readouterr().err and not (tmp_path / "new").exists()


def test_doi_dads_chooses_the_opengl_backend_before_mujoco_is_imported(tmp_path):
  """MuJoCo reads MUJOCO_GL once, at import: `doi dads` on a MuJoCo robot, from a shell without it, must choose one
  before anything imports mujoco, or the robot's videos fail for want of a display. point2d draws its own frames:
  no OpenGL probe there."""
  import os
  import subprocess
  import sys

  def probe(args):
    code = (
        "import sys\n"
        "from doi_jax import video\n"
        "def checked(log=print):\n"
        "  assert 'mujoco' not in sys.modules, 'mujoco was imported before MUJOCO_GL was chosen'\n"
        "  print('CHOSEN-BEFORE-MUJOCO')\n"
        "  sys.exit(0)\n"                                  # the rest of the command is not this test's
        "video.set_gl_backend = checked\n"
        "from doi_jax.cli import main\n"
        f"sys.exit(main({args!r}))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)

  out = str(tmp_path / "r")
  r = probe(["dads", "train", "--config", "smoke", "--env", "ant", "--out", out, "--no-progress"])
  assert r.returncode == 0 and "CHOSEN-BEFORE-MUJOCO" in r.stdout, r.stderr[-3000:]
  r = probe(["dads", "train", "--config", "smoke", "--out", out, "--no-progress", "--video-format", "gif",
             "--render-height", "32", "--render-width", "32"])
  assert r.returncode == 0 and "CHOSEN-BEFORE-MUJOCO" not in r.stdout, r.stderr[-3000:]
  assert len(json.loads((tmp_path / "r" / "eval.json").read_text())["videos"]) == 10
  # eval and plan read the env from the run's config.json
  (tmp_path / "r" / "config.json").write_text(json.dumps({"config": {"env": "ant"}}))
  r = probe(["dads", "eval", "--run", out])
  assert r.returncode == 0 and "CHOSEN-BEFORE-MUJOCO" in r.stdout, r.stderr[-3000:]


@pytest.mark.render
def test_the_fixed_camera_keeps_the_whole_path_in_view_and_shows_the_direction():
  """`--camera fixed` (the default of `doi dads` videos) films a robot from one still place: an ant moved along +x
  ends right of where it started, one moved along −x left of it, and both stay in the frame."""
  from envs.d4rl import ant
  m = ant.build_mj_model()
  q = np.tile(m.qpos0, (12, 1))

  def torso_column(frame, background):
    moved = np.abs(frame.astype(int) - background.astype(int)).sum(-1) > 60
    return np.nonzero(moved)[1].mean()

  for sign in (1.0, -1.0):
    path = q.copy()
    path[:, 0] = sign * np.linspace(0.0, 3.0, len(q))
    frames = ant.render_frames(path, height=96, width=128, camera="fixed")
    chex.assert_shape(frames, (12, 96, 128, 3))
    # the same still view without the ant: put it far below the floor, out of sight
    hidden = path[[0, -1]].copy()
    hidden[:, 2] = -50.0
    from envs.rendering import fixed_camera, model_frames
    cam = fixed_camera(m, path)
    empty = model_frames(m, hidden, 96, 128, camera=cam)
    start, end = torso_column(frames[0], empty[0]), torso_column(frames[-1], empty[1])
    assert sign * (end - start) > 20, (sign, start, end)
  # clips given the same fixed_view share one view: both ants start on the same pixels
  right, left = q.copy(), q.copy()
  right[:, 0], left[:, 0] = np.linspace(0.0, 3.0, len(q)), np.linspace(0.0, -3.0, len(q))
  both = np.concatenate([right, left])
  a, b = (ant.render_frames(p, height=96, width=128, camera="fixed", fixed_view=both) for p in (right, left))
  np.testing.assert_array_equal(a[0], b[0])
  assert not np.array_equal(a[-1], b[-1])


SMOKE = ["--config", "smoke", "--no-progress", "--no-video"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
  """A finished smoke run (6 iterations), to be copied and damaged."""
  run = tmp_path_factory.mktemp("smoke") / "run"
  assert cli.main(["dads", "train", "--out", str(run), *SMOKE]) == 0
  return run


def _refused(capsys, sub, folder, *says):
  """`doi dads SUB --run FOLDER` exits 2 with one stderr line holding every one of `says`."""
  capsys.readouterr()
  assert cli.main(["dads", sub, "--run", str(folder), *(["--goals", "2"] if sub == "plan" else [])]) == 2, sub
  err = capsys.readouterr().err
  assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
  for s in says:
    assert s in err, (s, err)


def _empty(folder):
  import shutil
  for p in folder.iterdir():
    shutil.rmtree(p) if p.is_dir() else p.unlink()


def test_a_damaged_policy_or_checkpoint_is_named_with_what_to_do(smoke_run, tmp_path, capsys):
  import shutil
  damaged = tmp_path / "damaged"
  shutil.copytree(smoke_run, damaged)
  _empty(damaged / "policy" / "6")              # orbax's "Must provide `args` of type `Composite`" before
  for sub in ("eval", "plan"):
    _refused(capsys, sub, damaged, f"{damaged / 'policy' / '6'} is damaged or incomplete", f"--out {damaged} --force")
  _empty(damaged / "checkpoints" / "6")         # so is an emptied checkpoint that a resume restores
  (damaged / "done.json").unlink()
  assert cli.main(["dads", "train", "--out", str(damaged), *SMOKE]) == 2
  assert f"{damaged / 'checkpoints' / '6'} is damaged or incomplete" in capsys.readouterr().err


def test_a_hand_edited_config_json_is_named_with_its_field(smoke_run, tmp_path, capsys):
  import shutil
  edited = tmp_path / "edited"
  shutil.copytree(smoke_run, edited)
  rec = json.loads((edited / "config.json").read_text())
  for change, says in (({"skill_dim": "x"}, "config field 'skill_dim' is 'x', not an integer"),
                       ({"hidden_sizes": [16, 1.5]}, "config field 'hidden_sizes' is [16, 1.5], not a list of"),
                       ({"alpha": True}, "config field 'alpha' is True, not a number"),
                       ({"bogus": 1}, "config field 'bogus' is not a field of DadsConfig"),
                       ({"skill_dim": 0}, "dads.skill_dim must be >= 1")):
    (edited / "config.json").write_text(json.dumps({**rec, "config": {**rec["config"], **change}}))
    for sub in ("eval", "plan"):
      _refused(capsys, sub, edited, str(edited / "config.json"), says)


def test_a_doi_run_or_an_unfinished_dads_run_says_what_it_is_and_what_to_run(tmp_path, capsys):
  doi = tmp_path / "doi_run"                    # what `doi train` writes
  (doi / "checkpoints" / "100").mkdir(parents=True)
  (doi / "config.json").write_text(json.dumps({"config": {"outer_steps": 100}, "dataset": {"obs_dim": 4}}))
  np.savez(doi / "ratios.npz", r=np.zeros(3))
  unfinished = tmp_path / "unfinished"
  with pytest.raises(KeyboardInterrupt):
    trainer.train(config.NAMED["smoke"], unfinished, progress=False, stop_after=2)
  for sub in ("eval", "plan"):
    _refused(capsys, sub, doi, f"{doi} is a `doi train` (DOI) run folder", f"`doi eval --run {doi}`")
    _refused(capsys, sub, unfinished, "has not finished training", f"the same `doi dads train --out {unfinished}` "
             "command again resumes it")


def test_training_a_new_policy_removes_the_plans_of_the_earlier_one(tmp_path, capsys):
  run = tmp_path / "run"
  train = ["dads", "train", "--config", "smoke", "--out", str(run), "--no-progress", "--no-video"]
  assert cli.main([*train, "--max-seconds", "1e-6"]) == 0
  assert cli.main(["dads", "plan", "--run", str(run), "--goals", "2", "--video-format", "gif", "--render-height", "32",
                   "--render-width", "32"]) == 0
  assert json.loads((run / "plan.json").read_text())["iterations"] == 2
  (run / ".plan-partial").mkdir()                       # a plan killed while it wrote its outputs
  capsys.readouterr()
  assert cli.main(train) == 0                           # continues the run: a new policy
  out = capsys.readouterr().out
  assert f"removed plan.json, plan.png, plan.gif from {run}: they planned with the earlier policy of iteration 2" in out
  assert not any((run / f).exists() for f in ("plan.json", "plan.png", "plan.gif", ".plan-partial"))
  assert json.loads((run / "eval.json").read_text())["iterations"] == 6
  assert cli.main(["dads", "plan", "--run", str(run), "--goals", "2", "--no-video"]) == 0
  assert json.loads((run / "plan.json").read_text())["iterations"] == 6
  assert cli.main(train) == 0                           # already trained: the policy and its plan stay
  assert "removed" not in capsys.readouterr().out and (run / "plan.json").exists()
