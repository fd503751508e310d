"""Generative Actor Critic (Tessler et al. 2019, "Distributional Policy Optimization"), as the
reproduction report of seed 001 describes it.

Networks:
- a generative actor G(s, tau) -> a, an implicit quantile network: `iqn` maps the state and a
  quantile vector tau ~ U[0, 1]^A to an action in one pass; `aiqn` produces one action dimension at
  a time, dimension j from (s, a_<j, tau_j) (autoregressive); the actor itself draws every sample
  the update needs (the report's "delayed" actor is the trained one), so it has no target copy;
- a value network v(s) and twin critics Q_1, Q_2 (Fujimoto et al. 2018), each with a target copy
  that starts equal (line 3 of the paper's Algorithm 2) and is soft-updated: x' <- tau x + (1 - tau) x'.

One update on a minibatch (s, a, r, s'):
  value   y_v = min_i (1/K) sum_j Q'_i(s, a~_j),  a~_j ~ G(s, .)        v <- argmin (y_v - v(s))^2
  critics y_Q = r + gamma (1 - done) v'(s')                           Q_i <- argmin (y_Q - Q_i(s, a + e))^2
          with e = clip(N(0, critic_noise), +-noise_clip): the report's critic regularisation by
          perturbing buffer actions ("necessary"; TD3's smoothing on the buffer action)
  actor   candidates: N actor samples and N uniform random actions per state; keep those with
          positive advantage A = min_i Q'_i(s, a) - v'(s) (target networks); regress the actor's
          quantiles onto them with the Huber quantile loss (report Eqs. 4-5), per action dimension:
            rho_tau(u) = |tau - 1{u < 0}| L_kappa(u) / kappa,  u = a*_j - G(s, tau)_j

Acting: G(s, tau ~ U) plus Gaussian (or Ornstein-Uhlenbeck) exploration noise; deterministic acting
uses the median tau = 0.5. The roll-out period before updates is the loop's warm-up (uniform actions:
ours; the report's roll-out draws from the untrained actor). Hyperparameters: the report's where it
gives them (exploration noise 0.2 Gaussian, OU for LunarLander), ours otherwise (widths, K, N, kappa,
rates: see GACConfig).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cugro_ros.core.agents.networks import QNetwork, action_scaling, adam, mlp, seeded_init, soft_update
from cugro_ros.core.agents.quantile import IQNActor, cosine_embedding, huber_quantile_loss
from cugro_ros.core.agents.replay import Batch

ACTORS = ("iqn", "aiqn")
NOISES = ("gaussian", "ou", "none")


@dataclass
class GACConfig:
    actor: str = "iqn"               # iqn | aiqn
    hidden: tuple[int, ...] = (256, 256)
    quantile_features: int = 64      # cosine features per quantile (IQN's embedding, Dabney et al. 2018)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    value_lr: float = 1e-3
    batch_size: int = 128            # the report's IQN runs
    gamma: float = 0.99
    tau: float = 0.005
    value_samples: int = 16          # K of y_v
    candidates: int = 16             # N actor samples + N uniform actions per state
    quantile_samples: int = 16       # taus drawn per state for the quantile loss
    kappa: float = 0.1               # Huber threshold (actions live in [-1, 1])
    critic_noise: float = 0.2        # critic regularisation: perturbation of buffer actions
    noise_clip: float = 0.5
    exploration: str = "gaussian"    # gaussian | ou | none
    exploration_noise: float = 0.2   # the report's Gaussian std (the paper: 0.1)
    ou_theta: float = 0.15
    normalize_observations: bool = False   # running mean / std of the observations seen by `act`

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.actor not in ACTORS:
            raise ValueError(f"gac: actor must be one of {list(ACTORS)}, got {self.actor!r}")
        if self.exploration not in NOISES:
            raise ValueError(f"gac: exploration must be one of {list(NOISES)}, got {self.exploration!r}")
        if not (0 <= self.gamma <= 1 and 0 < self.tau <= 1 and min(self.value_samples, self.candidates,
                self.quantile_samples, self.batch_size, self.quantile_features) >= 1 and self.kappa > 0
                and self.critic_noise >= 0 and self.noise_clip >= 0 and self.exploration_noise >= 0):
            raise ValueError(f"gac: gamma in [0, 1], tau in (0, 1], sample counts >= 1, kappa > 0, noises >= 0 "
                             f"needed, got {self}")


class AIQNActor(nn.Module):
    """G(s, tau)_j = g(psi(s), a_<j, j, tau_j): one shared network called once per action dimension,
    the previous dimensions' actions as input (zeros past j), the dimension as a one-hot."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], features: int):
        super().__init__()
        self.act_dim, self.features = act_dim, features
        width = hidden[0]
        self.state = nn.Sequential(nn.Linear(obs_dim, width), nn.ReLU())
        self.context = nn.Sequential(nn.Linear(2 * act_dim, width), nn.ReLU())   # [a_<j masked, one_hot(j)]
        self.quantile = nn.Sequential(nn.Linear(features, width), nn.ReLU())
        self.head = mlp(width, 1, hidden[1:])
        self.register_buffer("eye", torch.eye(act_dim))

    def dimension(self, state_emb: torch.Tensor, previous: torch.Tensor, j: int, tau_j: torch.Tensor) -> torch.Tensor:
        b = state_emb.shape[0]
        mask = torch.zeros(self.act_dim, device=previous.device)
        mask[:j] = 1.0
        ctx = torch.cat([previous * mask, self.eye[j].expand(b, -1)], dim=1)
        h = state_emb * self.context(ctx) * self.quantile(cosine_embedding(tau_j[:, None], self.features))
        return torch.tanh(self.head(h))[:, 0]

    def forward(self, obs: torch.Tensor, tau: torch.Tensor, teacher: torch.Tensor | None = None) -> torch.Tensor:
        """Sample sequentially; with `teacher` (B, A), dimension j conditions on teacher[:, :j] (training)."""
        s = self.state(obs)
        out = torch.zeros(obs.shape[0], self.act_dim, device=obs.device)
        for j in range(self.act_dim):
            previous = teacher if teacher is not None else out.detach().clone()
            out = out.clone()
            out[:, j] = self.dimension(s, previous, j, tau[:, j])
        return out


def positive_advantage(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The actor's targets: the candidates whose advantage Q - v is positive (mask, same shape as q)."""
    return (q - v) > 0


class OrnsteinUhlenbeck:
    def __init__(self, act_dim: int, sigma: float, theta: float, rng: np.random.Generator, dt: float = 1e-2):
        self.sigma, self.theta, self.dt, self.rng = sigma, theta, dt, rng
        self.x = np.zeros(act_dim)

    def __call__(self) -> np.ndarray:
        self.x += self.theta * -self.x * self.dt + self.sigma * math.sqrt(self.dt) * self.rng.normal(size=self.x.shape)
        return self.x.copy()

    def reset(self) -> None:
        self.x[:] = 0.0


class GAC:
    kind = "gac"

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config: GACConfig | None = None,
                 seed: int = 0):
        self.config = cfg = config or GACConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.action_low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.action_high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        scale, bias = action_scaling(self.action_low, self.action_high)
        self.scale, self.bias = scale, bias
        actor_cls = IQNActor if cfg.actor == "iqn" else AIQNActor
        with seeded_init(seed):
            self.actor = actor_cls(obs_dim, act_dim, cfg.hidden, cfg.quantile_features)
            self.value = mlp(obs_dim, 1, cfg.hidden)
            self.qf1 = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf2 = QNetwork(obs_dim, act_dim, cfg.hidden)
        self.value_target = copy.deepcopy(self.value)
        self.qf1_target, self.qf2_target = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        self.actor_optimizer = adam(self.actor.parameters(), cfg.actor_lr)
        self.value_optimizer = adam(self.value.parameters(), cfg.value_lr)
        self.q_optimizer = adam([*self.qf1.parameters(), *self.qf2.parameters()], cfg.critic_lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.ou = OrnsteinUhlenbeck(act_dim, cfg.exploration_noise, cfg.ou_theta, self.rng)
        self.obs_count, self.obs_mean, self.obs_m2 = 0, np.zeros(obs_dim), np.zeros(obs_dim)
        self.updates = 0

    # -- the normalised spaces the networks live in -----------------------------------------------
    def norm_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Env actions -> [-1, 1]^A."""
        return (actions - self.bias) / self.scale

    def norm_obs(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.config.normalize_observations or self.obs_count < 2:
            return obs
        std = np.sqrt(self.obs_m2 / (self.obs_count - 1)) + 1e-6
        return (obs - torch.as_tensor(self.obs_mean, dtype=obs.dtype)) / torch.as_tensor(std, dtype=obs.dtype)

    def _track(self, obs: np.ndarray) -> None:
        self.obs_count += 1                     # Welford's running mean and variance
        delta = obs - self.obs_mean
        self.obs_mean += delta / self.obs_count
        self.obs_m2 += delta * (obs - self.obs_mean)

    def sample_actions(self, actor: nn.Module, obs: torch.Tensor, n: int) -> torch.Tensor:
        """n actions per state from G(s, tau ~ U): (B, obs_dim) -> (B, n, A) in [-1, 1]."""
        b = obs.shape[0]
        tau = torch.rand(b * n, self.act_dim, generator=self.generator)
        return actor(obs.repeat_interleave(n, dim=0), tau).reshape(b, n, self.act_dim)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        raw = np.asarray(obs, dtype=np.float64)
        if self.config.normalize_observations and not deterministic:
            self._track(raw)
        o = self.norm_obs(torch.as_tensor(raw, dtype=torch.float32).reshape(1, -1))
        tau = torch.full((1, self.act_dim), 0.5) if deterministic else torch.rand(1, self.act_dim,
                                                                                  generator=self.generator)
        a = self.actor(o, tau)[0].double().numpy()
        if not deterministic:
            if self.config.exploration == "gaussian":
                a = a + self.rng.normal(0.0, self.config.exploration_noise, size=a.shape)
            elif self.config.exploration == "ou":
                a = a + self.ou()
        env = a * self.scale.double().numpy() + self.bias.double().numpy()
        return np.clip(env, self.action_low, self.action_high)

    def end_episode(self) -> None:
        self.ou.reset()

    # -- one update ----------------------------------------------------------------------------------------
    def min_q(self, q1: nn.Module, q2: nn.Module, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """min_i Q_i(s, a) for actions (B, n, A) -> (B, n)."""
        b, n, _ = actions.shape
        s = obs.repeat_interleave(n, dim=0)
        a = actions.reshape(b * n, -1)
        return torch.min(q1(s, a), q2(s, a)).reshape(b, n)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        obs, next_obs = self.norm_obs(batch.obs), self.norm_obs(batch.next_obs)
        actions = self.norm_actions(batch.actions)
        b = obs.shape[0]
        # value: y_v = min_i (1/K) sum_j Q'_i(s, a~_j), a~ ~ G(s, .)   (the mean inside the min: the report's
        # note on line 14 of Algorithm 2)
        with torch.no_grad():
            sampled = self.sample_actions(self.actor, obs, cfg.value_samples)
            s = obs.repeat_interleave(cfg.value_samples, dim=0)
            a = sampled.reshape(b * cfg.value_samples, -1)
            y_v = torch.min(self.qf1_target(s, a).reshape(b, -1).mean(1, keepdim=True),
                            self.qf2_target(s, a).reshape(b, -1).mean(1, keepdim=True))
        value_loss = F.mse_loss(self.value(obs), y_v)
        self.value_optimizer.zero_grad(set_to_none=True)
        value_loss.backward()
        self.value_optimizer.step()
        # critics: y_Q = r + gamma (1 - done) v'(s'), on perturbed buffer actions (regularisation)
        with torch.no_grad():
            y_q = batch.rewards + cfg.gamma * (1.0 - batch.terminated) * self.value_target(next_obs)
            noise = (torch.randn(actions.shape, generator=self.generator) * cfg.critic_noise).clamp(
                -cfg.noise_clip, cfg.noise_clip)
            perturbed = (actions + noise).clamp(-1.0, 1.0)
        q1, q2 = self.qf1(obs, perturbed), self.qf2(obs, perturbed)
        q_loss = F.mse_loss(q1, y_q) + F.mse_loss(q2, y_q)
        self.q_optimizer.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_optimizer.step()
        # actor: candidates with positive advantage under the target networks, quantile regression onto them
        with torch.no_grad():
            from_actor = self.sample_actions(self.actor, obs, cfg.candidates)
            uniform = torch.rand(b, cfg.candidates, self.act_dim, generator=self.generator) * 2.0 - 1.0
            candidates = torch.cat([from_actor, uniform], dim=1)                               # (B, 2N, A)
            keep = positive_advantage(self.min_q(self.qf1_target, self.qf2_target, obs, candidates),
                                      self.value_target(obs))                                # (B, 2N)
        actor_loss = self.quantile_loss(obs, candidates, keep)
        if actor_loss is not None:
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
        soft_update(self.value_target, self.value, cfg.tau)
        soft_update(self.qf1_target, self.qf1, cfg.tau)
        soft_update(self.qf2_target, self.qf2, cfg.tau)
        self.updates += 1
        return {"value_loss": value_loss.item(), "q_loss": q_loss.item(), "q1": q1.mean().item(),
                "actor_loss": actor_loss.item() if actor_loss is not None else float("nan"),
                "kept": keep.float().mean().item()}

    def quantile_loss(self, obs: torch.Tensor, targets: torch.Tensor, keep: torch.Tensor) -> torch.Tensor | None:
        """Mean Huber quantile loss of G(s, tau_m) against every kept target a*_k of the same state,
        summed over action dimensions; None when no candidate of the batch was kept."""
        if not bool(keep.any()):
            return None
        cfg = self.config
        b, n_t, a_dim = targets.shape
        m = cfg.quantile_samples
        tau = torch.rand(b * m, a_dim, generator=self.generator)
        rep_obs = obs.repeat_interleave(m, dim=0)
        if isinstance(self.actor, AIQNActor):
            # one kept target per (state, tau): dimension j is regressed onto its a*_j, conditioned on its
            # a*_<j (teacher forcing): a one-sample estimate of the conditional quantile loss
            pick = torch.multinomial(keep.float() + 1e-12, m, replacement=True, generator=self.generator)  # (B, m)
            teacher = torch.gather(targets, 1, pick[:, :, None].expand(-1, -1, a_dim)).reshape(b * m, a_dim)
            pred = self.actor(rep_obs, tau, teacher=teacher)
            loss = huber_quantile_loss(teacher, pred, tau, cfg.kappa).sum(-1).reshape(b, m)
            has = keep.any(dim=1).float()[:, None]                    # states with at least one kept target
            return (loss * has).sum() / (has.sum() * m)
        pred = self.actor(rep_obs, tau).reshape(b, m, 1, a_dim)
        loss = huber_quantile_loss(targets[:, None, :, :], pred, tau.reshape(b, m, 1, a_dim),
                                   cfg.kappa).sum(-1)                                            # (B, m, n_t)
        mask = keep[:, None, :].float()
        return (loss * mask).sum() / (mask.sum() * m)
