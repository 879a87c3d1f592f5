"""A plain PyTorch implementation of one DOI outer step (the baseline of bench_doi.py).

Same networks, batch and phase structure as doi_jax/doi (Phase 1: K steps of the KL dual for
all skills, rewards computed on each batch's rows; η's normaliser and φ_z on `ratio_rows`
statistics rows; Phase 2: K steps of discriminator ensemble + skill policy;
Phase 3: φ_z and K Adam steps on μ). Skill families (value nets, DISDAIN members) are batched
ensembles (one bmm per layer), the efficient way to write them in PyTorch; everything stays on
the device. Written for timing: it is not part of the package and not tested for learning. Its skill
reward is eq. 19's, (1 − σ)·disc + σ·log η_E; doi_jax's default divides it by σ, at the same cost.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

MEAN_CLAMP, LOG_STD_MIN, LOG_STD_MAX, ATANH_CLIP = 7.24, -5.0, 2.0, 1.0 - 1e-6


class EnsembleLinear(nn.Module):
  """x [E, B, in] -> [E, B, out], independent weights per member."""

  def __init__(self, members: int, d_in: int, d_out: int):
    super().__init__()
    bound = 1.0 / math.sqrt(d_in)
    self.w = nn.Parameter(torch.empty(members, d_in, d_out).uniform_(-bound, bound))
    self.b = nn.Parameter(torch.zeros(members, 1, d_out))

  def forward(self, x):
    return torch.baddbmm(self.b, x, self.w)


def ensemble_mlp(members, d_in, hidden, d_out):
  layers, d = [], d_in
  for h in hidden:
    layers += [EnsembleLinear(members, d, h), nn.ReLU()]
    d = h
  layers.append(EnsembleLinear(members, d, d_out))
  return nn.Sequential(*layers)


def mlp(d_in, hidden, d_out, act=nn.ReLU):
  layers, d = [], d_in
  for h in hidden:
    layers += [nn.Linear(d, h), act()]
    d = h
  layers.append(nn.Linear(d, d_out))
  return nn.Sequential(*layers)


def log_mean_exp(x, dim=-1):
  return torch.logsumexp(x, dim=dim) - math.log(x.shape[dim])


def tanh_gaussian_log_prob(mean, log_std, a):
  a = a.clamp(-ATANH_CLIP, ATANH_CLIP)
  u = torch.atanh(a)
  z = (u - mean) * torch.exp(-log_std)
  gauss = -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)
  log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
  return (gauss - log_det).sum(-1)


class TorchDOI:
  """One sweep entry of DOI on tensors already on `device`."""

  def __init__(self, cfg, obs, next_obs, actions, not_terminal, proj, init_idx, log_eta_e, device,
               epsilon=1.0):
    self.cfg, self.dev = cfg, device
    self.obs, self.next_obs, self.actions = obs, next_obs, actions
    self.not_terminal, self.proj, self.init_idx, self.log_eta_e = not_terminal, proj, init_idx, log_eta_e
    self.n, d = obs.shape
    a, p, z, m = actions.shape[1], proj.shape[1], cfg.num_skills, cfg.disdain_members
    self.z, self.m, self.eps = z, m, epsilon
    self.value = ensemble_mlp(z, d, cfg.value_hidden, 1).to(device)
    self.disc = ensemble_mlp(m, p, cfg.disc_hidden, z).to(device)
    self.policy = mlp(d + z, cfg.policy_hidden, 2 * a).to(device)
    self.mu = torch.full((z,), cfg.mu_init, device=device, requires_grad=True)
    self.opt_v = torch.optim.Adam(self.value.parameters(), lr=cfg.value_lr)
    self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=cfg.disc_lr)
    self.opt_p = torch.optim.Adam(self.policy.parameters(), lr=cfg.policy_lr)
    self.opt_mu = torch.optim.Adam([self.mu], lr=cfg.mu_lr)
    self.eye = torch.eye(z, device=device)
    self.chunk = min(cfg.eval_chunk, self.n)

  def v(self, x):  # [B, D] -> [Z, B]
    return self.value(x.unsqueeze(0).expand(self.z, -1, -1))[..., 0]

  def disc_logits(self, x):  # [B, P] -> [M, B, Z]
    return self.disc(x.unsqueeze(0).expand(self.m, -1, -1))

  @torch.no_grad()
  def reward_rows(self, disc, sig, i):
    """R_z [Z, B] of rows i from the discriminator `disc` as it was before Phase 2."""
    logq = F.log_softmax(disc(self.proj[i].unsqueeze(0).expand(self.m, -1, -1)), -1)
    log_qbar = torch.logsumexp(logq, 0) - math.log(self.m)
    h_bar = -(log_qbar.exp() * log_qbar).sum(-1)
    h_mem = -(logq.exp() * logq).sum(-1).mean(0)
    bonus = (h_bar - h_mem).clamp_min(0)
    term = (math.log(self.z) + log_qbar.clamp_min(-30.0) + self.cfg.disdain_scale * bonus[:, None]).T / self.z
    return (1 - sig)[:, None] * self.cfg.disc_reward_scale * term + sig[:, None] * self.log_eta_e[i][None]

  @torch.no_grad()
  def residual_rows(self, disc, sig, i):
    """e [Z, B] of rows i."""
    r, b = self.reward_rows(disc, sig, i), i.shape[0]
    both = self.v(torch.cat([self.obs[i], self.next_obs[i]], 0))
    return r + self.cfg.gamma * self.not_terminal[i] * both[:, b:] - both[:, :b]

  def phase1(self, disc, sig):
    cfg, b = self.cfg, self.cfg.batch_size
    for _ in range(cfg.grad_steps):
      i = torch.randint(0, self.n, (b,), device=self.dev)
      i0 = self.init_idx[torch.randint(0, self.init_idx.shape[0], (b,), device=self.dev)]
      r = self.reward_rows(disc, sig, i)
      both = self.v(torch.cat([self.obs[i], self.next_obs[i]], 0))
      v, v_next = both[:, :b], both[:, b:]
      e = r + cfg.gamma * self.not_terminal[i] * v_next - v
      loss = ((1 - cfg.gamma) * self.v(self.obs[i0]).mean(-1) + log_mean_exp(e)).sum()
      self.opt_v.zero_grad(set_to_none=True)
      loss.backward()
      self.opt_v.step()

  @torch.no_grad()
  def statistics(self, disc, sig):
    """log η [Z, S] on the statistics rows (all rows up to ratio_rows, else drawn) and log E[exp e]."""
    s = self.cfg.ratio_rows
    rows = (torch.arange(self.n, device=self.dev) if self.n <= s
            else torch.randint(0, self.n, (s,), device=self.dev))
    e = torch.cat([self.residual_rows(disc, sig, rows[k:k + self.chunk])
                   for k in range(0, rows.shape[0], self.chunk)], 1)
    log_norm = log_mean_exp(e)
    return rows, self.clip(e - log_norm[:, None]), log_norm

  def clip(self, x):
    return x.clamp(-self.cfg.log_ratio_clip, self.cfg.log_ratio_clip)

  def phase2(self, disc, sig, log_norm):
    cfg, b, z = self.cfg, self.cfg.batch_size, self.z
    for _ in range(cfg.grad_steps):
      i = torch.randint(0, self.n, (b,), device=self.dev)
      w = self.clip(self.residual_rows(disc, sig, i) - log_norm[:, None]).exp()
      logq = F.log_softmax(self.disc_logits(self.proj[i]), -1)
      loss_d = -torch.einsum("zb,mbz->m", w, logq).mean() / (b * z)
      self.opt_d.zero_grad(set_to_none=True)
      loss_d.backward()
      self.opt_d.step()
      x = torch.cat([self.obs[i].unsqueeze(0).expand(z, -1, -1), self.eye[:, None, :].expand(z, b, z)], -1)
      mean, log_std = self.policy(x).chunk(2, -1)
      logp = tanh_gaussian_log_prob(mean.clamp(-MEAN_CLAMP, MEAN_CLAMP),
                                    log_std.clamp(LOG_STD_MIN, LOG_STD_MAX), self.actions[i].unsqueeze(0))
      loss_p = -(w * logp).mean()
      self.opt_p.zero_grad(set_to_none=True)
      loss_p.backward()
      self.opt_p.step()

  def phase3(self, rows, log_eta):
    with torch.no_grad():
      phi = (log_eta.exp() * (log_eta - self.log_eta_e[rows][None])).mean(-1)
    for _ in range(self.cfg.grad_steps):
      loss = (torch.sigmoid(self.mu) * (self.eps - phi)).sum()
      self.opt_mu.zero_grad(set_to_none=True)
      loss.backward()
      self.opt_mu.step()
      with torch.no_grad():
        self.mu.clamp_(-self.cfg.mu_clip, self.cfg.mu_clip)
    return phi

  def outer_step(self):
    disc = copy.deepcopy(self.disc)  # R_z uses the discriminator of the step's start (Phase 1, η)
    sig = torch.sigmoid(self.mu).detach()
    self.phase1(disc, sig)
    rows, log_eta, log_norm = self.statistics(disc, sig)
    self.phase2(disc, sig, log_norm)
    return self.phase3(rows, log_eta)
