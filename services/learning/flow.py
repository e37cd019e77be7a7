"""Conditional flow matching in the pi0 convention.

x_t = t * eps + (1 - t) * x, with t ~ Beta(alpha, beta) (noisy times favoured) and the network trained to
predict the velocity v = eps - x. Sampling integrates dx/dt = v from t = 1 (pure noise) to t = 0 with a
fixed number of Euler steps. The initial noise is an explicit input everywhere: DSRL steers it, and the
same noise must always give the same output.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

# pi0 keeps t away from exactly 0 so the velocity target is never evaluated on clean data alone.
_T_MIN = 0.001


def time_embedding(t: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0) -> torch.Tensor:
    """Sinusoidal embedding of t in [0, 1], ``[...] -> [..., dim]``, with openpi's period range."""
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float32, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    angles = t.unsqueeze(-1).float() * (2 * math.pi / period)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class FlowHead(nn.Module):
    """MLP velocity field v(x_t, t | cond) over a flat target of ``target_dim`` numbers.

    The first layer is split into x, cond and time parts so a sampler projects the condition and the fixed
    inference times once per call, leaving only the x path inside the Euler loop; the loop calls the
    functional ops directly because at batch 1 module-call overhead costs as much as the matmuls.
    """

    def __init__(self, target_dim: int, cond_dim: int, hidden_dim: int, num_layers: int, time_embed_dim: int):
        super().__init__()
        self.target_dim = target_dim
        self.time_embed_dim = time_embed_dim
        self.x_in = nn.Linear(target_dim, hidden_dim, bias=False)
        self.cond_in = nn.Linear(cond_dim, hidden_dim)
        self.time_in = nn.Linear(time_embed_dim, hidden_dim, bias=False)
        self.hidden = nn.ModuleList(nn.Linear(hidden_dim, hidden_dim) for _ in range(num_layers - 1))
        self.out = nn.Linear(hidden_dim, target_dim)

    def project_time(self, t: torch.Tensor) -> torch.Tensor:
        return self.time_in(time_embedding(t, self.time_embed_dim))

    def _trunk(self, pre_activation: torch.Tensor) -> torch.Tensor:
        h = pre_activation
        for layer in self.hidden:
            h = F.linear(F.silu(h), layer.weight, layer.bias)
        return F.linear(F.silu(h), self.out.weight, self.out.bias)

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self._trunk(self.x_in(x) + self.cond_in(cond) + self.project_time(t))

    def loss(self, target: torch.Tensor, cond: torch.Tensor, rng: np.random.Generator, alpha: float, beta: float,
             weights: torch.Tensor | None = None) -> torch.Tensor:
        """Mean squared velocity error; ``target`` is ``[B, D]``, ``weights`` (0/1 per entry) masks padding."""
        batch = target.shape[0]
        # Drawn with numpy on the host: one seeded stream, the same on every device.
        t = torch.from_numpy(rng.beta(alpha, beta, size=batch).astype(np.float32) * (1 - _T_MIN) + _T_MIN)
        noise = torch.from_numpy(rng.standard_normal(tuple(target.shape), dtype=np.float32))
        t, noise = t.to(target.device), noise.to(target.device)
        x_t = t[:, None] * noise + (1 - t[:, None]) * target
        error = (self(x_t, t, cond) - (noise - target)).square()
        if weights is None:
            return error.mean()
        return (error * weights).sum() / weights.sum().clamp_min(1.0)

    @torch.inference_mode()
    def sample(self, noise: torch.Tensor, cond: torch.Tensor, num_steps: int) -> torch.Tensor:
        """Euler-integrate from ``noise`` at t = 1 to t = 0; ``cond`` is ``[B, cond_dim]`` for ``noise [B, D]``."""
        dt = 1.0 / num_steps
        times = 1.0 - dt * torch.arange(num_steps, dtype=torch.float32, device=cond.device)
        # [steps, B, hidden]: everything of the first layer that does not depend on x.
        offsets = self.cond_in(cond).unsqueeze(0) + self.project_time(times).unsqueeze(1)
        x_weight = self.x_in.weight.t()
        x = noise
        for step in range(num_steps):
            velocity = self._trunk(torch.addmm(offsets[step], x, x_weight))
            x = torch.add(x, velocity, alpha=-dt)
        return x
