"""The one place that says, per env, what `doi eval` reports beyond the return: the behaviour statistic that shows
how the skills differ (`BEHAVIOUR`), and the features φ of the successor representation ψ_z (`phi_names`).

A behaviour statistic is built from one per-episode quantity: the mean over the episode's steps (alive ones, as every
per-episode number of the Monte Carlo) of a per-step vector of the state's info. Per skill it is summarised over
the episodes; per sweep entry one number says how far apart the skills are, with a bootstrap 95% CI (episodes
resampled per skill, `metrics.bootstrap_ci95`):

  kind "std"        std over skills of the skills' mean (a scalar quantity)
  kind "direction"  mean over skill pairs of the angle between the skills' mean planar velocities, in degrees
                    (0: all travel the same way, 180: opposite ways); per skill its heading (deg, 0 = +x, 90 = +y)
                    and speed (m/s). A skill that barely moves has no meaningful heading: read it with its speed.

  env           per-step quantity                         per skill (online.skills)   across skills (online)
  solo12_*      base height, info base_height (m)         base_height                 base_height_std
  walker2d      torso height, info base_height (m)        base_height                 base_height_std
  halfcheetah   torso height, info base_height (m)        base_height                 base_height_std
  ant           torso planar velocity, info qvel[0:2]     direction_of_travel         heading_spread_deg
                (world frame, m/s)
  point2d       velocity, info qvel (m/step)             direction_of_travel         heading_spread_deg

Why these: walker2d and halfcheetah are planar and all their skills run along x, so what differs is the gait, and the
torso height shows the posture of a gait (an upright vs a crouched or hopping walker; a cheetah on its front legs,
on its back legs or flipped onto its back sits at different heights), as Solo12's base height does. The ant can
walk any way in the plane: its skills differ first by where they go, the direction of travel.

Solo12 has reported its base-height std from the start; its entries set `describe=False`, so that its eval.json and
report.md stay as they were (no `online.behaviour` / `online.psi_features` descriptors, no normalised score unless
its data records reference returns). Envs without an entry (registered by users) get the base-height std when their
info has `base_height`, and no other behaviour statistic.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from doi_jax import metrics


@dataclasses.dataclass(frozen=True)
class Behaviour:
  """One env's behaviour statistic (see the module docstring)."""

  quantity: str
  """What the per-episode quantity is (report.md), e.g. "torso height"."""
  unit: str
  """Its unit (report.md)."""
  kind: str
  """"std" or "direction"."""
  info_key: str
  """The info entry read at every step (after the step, as the base height)."""
  index: tuple[int, ...] | None = None
  """Entries of that info array (None: the scalar itself)."""
  per_skill: str = "base_height"
  """Key of each skill's (and the expert's) value in eval.json's online.skills / online.expert."""
  across: str = "base_height_std"
  """Key of the per-sweep-entry list (value, 95% CI) in eval.json's online."""
  describe: bool = True
  """Write the descriptor online.behaviour (and the other descriptors of an extended summary) into eval.json."""

  @property
  def recorded(self) -> bool:
    """The rollout records the quantity itself (False: it is the base height, which every rollout records)."""
    return not (self.info_key == "base_height" and self.index is None)

  @property
  def statistic(self) -> str:
    """What the across-skills number is, in words."""
    if self.kind == "std":
      return f"std over skills of the mean {self.quantity} ({self.unit})"
    return (f"mean over skill pairs of the angle between the skills' directions of travel (deg), from the "
            f"{self.quantity}")

  def descriptor(self) -> dict:
    return {"quantity": self.quantity, "unit": self.unit, "kind": self.kind, "per_skill": self.per_skill,
            "across_skills": self.across, "statistic": self.statistic,
            "read_from": f"info[{self.info_key!r}]" + ("" if self.index is None else f"[{list(self.index)}]")}


_HEIGHT = dict(kind="std", info_key="base_height", unit="m")

BEHAVIOUR: dict[str, Behaviour] = {
    "solo12_locomotion": Behaviour(quantity="base height", describe=False, **_HEIGHT),
    "solo12_obstacle": Behaviour(quantity="base height", describe=False, **_HEIGHT),
    "walker2d": Behaviour(quantity="torso height", **_HEIGHT),
    "halfcheetah": Behaviour(quantity="torso height", **_HEIGHT),
    "ant": Behaviour(quantity="torso planar velocity", unit="m/s", kind="direction", info_key="qvel", index=(0, 1),
                     per_skill="direction_of_travel", across="heading_spread_deg"),
    "point2d": Behaviour(quantity="velocity", unit="m/step", kind="direction", info_key="qvel", index=(0, 1),
                         per_skill="direction_of_travel", across="heading_spread_deg"),
}


def of(env_name: str | None) -> Behaviour | None:
  """The behaviour statistic of env `env_name` (None: none beyond the base-height std, when there is a height)."""
  return BEHAVIOUR.get(env_name or "")


def phi_names(env_name: str | None) -> list[str] | None:
  """Names of the entries of φ (info["phi"]) of env `env_name`, where the env says (the D4RL envs' layouts)."""
  from envs.d4rl.layouts import LAYOUTS  # pure Python
  lay = LAYOUTS.get(env_name or "")
  return None if lay is None else list(lay["phi_names"])


# --- per skill and across skills (host side) -------------------------------------------------------------------------
def heading_deg(v) -> np.ndarray:
  """Heading (deg, 0 = +x, 90 = +y) of planar velocities `v [..., 2]`."""
  v = np.asarray(v, np.float64)
  return np.degrees(np.arctan2(v[..., 1], v[..., 0]))


def mean_pairwise_angle(v) -> float:
  """Mean over skill pairs of the angle (deg, 0–180) between the planar velocities `v [Z, 2]`."""
  a = np.radians(heading_deg(v))
  ps = metrics.pairs(len(a))
  if not ps:
    return 0.0
  return float(np.degrees(np.mean([abs(np.angle(np.exp(1j * (a[i] - a[j])))) for i, j in ps])))


def per_skill(beh: Behaviour, x: np.ndarray) -> dict:
  """One skill's summary of the per-episode quantity `x [B]` or `[B, k]`."""
  x = np.asarray(x, np.float64)
  if beh.kind == "std":
    return metrics.mean_ci95(x.reshape(x.shape[0]))
  m = x.mean(axis=0)
  return {"heading_deg": float(heading_deg(m)), "speed": float(np.linalg.norm(m)),
          "vx": metrics.mean_ci95(x[:, 0]), "vy": metrics.mean_ci95(x[:, 1]), "n": int(x.shape[0])}


def across_skills(beh: Behaviour, x: np.ndarray, bootstrap: int, seed: int) -> dict:
  """The across-skills number of one sweep entry from `x [Z, B]` or `[Z, B, k]`, with its bootstrap 95% CI."""
  if beh.kind == "std":
    return metrics.bootstrap_ci95(lambda m: float(np.std(m)), x, bootstrap, seed)
  return metrics.bootstrap_ci95(mean_pairwise_angle, x, bootstrap, seed)
