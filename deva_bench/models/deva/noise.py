"""Noise conditioning of the video expert, selected by ``video.noise``.

- ``edm``: EDM preconditioning (Karras et al.) with ``sigma_data``; the noise embedding reads
  250 * log(sigma) / 4; loss weight (sigma^2 + sigma_d^2) / (sigma sigma_d)^2.
- ``cosmos_rf``: Cosmos-Predict2's rectified-flow scaling (sigma_data 1): with t = sigma / (1 + sigma)
  the network sees (1 - t) x_sigma = (1 - t) x0 + t eps and predicts the velocity eps - x0
  (x0 = (1 - t) x_sigma - t v); the noise embedding reads t; loss weight (1 + sigma)^2 / sigma^2
  (a velocity MSE); training sigma is multiplied by sqrt(latent frames) (its ``adjust_video_noise``).

Both keep the same sigma parameterisation (x_sigma = x0 + sigma eps), so the Karras sampling
schedule and the Euler steps of ``DevaModel`` are shared.
"""
from __future__ import annotations

import math

import torch

from deva_bench.models.deva.config import VideoConfig
from deva_bench.models.deva.losses import edm_weight


class EDMNoise:
    """EDM preconditioning (the ``tiny`` default)."""

    def __init__(self, cfg: VideoConfig):
        self.cfg = cfg

    def precond(self, sigma: torch.Tensor):
        """(c_skip, c_out, c_in) broadcast over (B, C, F, h, w), and the noise embedding input (B,)."""
        sd = self.cfg.sigma_data
        s = sigma.float()[:, None, None, None, None]
        c_skip = sd ** 2 / (s ** 2 + sd ** 2)
        c_out = s * sd / (s ** 2 + sd ** 2).sqrt()
        c_in = 1 / (s ** 2 + sd ** 2).sqrt()
        return c_skip, c_out, c_in, self.embed_input(sigma)

    def embed_input(self, sigma: torch.Tensor) -> torch.Tensor:
        """What the noise embedding's sinusoid reads for noise level ``sigma``."""
        return (sigma.float().log() / 4) * 250.0

    def loss_weight(self, sigma: torch.Tensor) -> torch.Tensor:
        return edm_weight(sigma, self.cfg.sigma_data)

    def training_sigma(self, b: int, latent_frames: int, device, generator=None) -> torch.Tensor:
        """log sigma ~ N(p_mean, p_std)."""
        v = self.cfg
        return (torch.randn(b, device=device, generator=generator) * v.p_std + v.p_mean).exp()


class CosmosRFNoise(EDMNoise):
    """Cosmos-Predict2's ``RectifiedFlowScaling`` (t scaling factor 1, sigma_data 1)."""

    def precond(self, sigma: torch.Tensor):
        t = self.t(sigma)[:, None, None, None, None]
        return 1.0 - t, -t, 1.0 - t, self.embed_input(sigma)

    @staticmethod
    def t(sigma: torch.Tensor) -> torch.Tensor:
        s = sigma.float()
        return s / (s + 1.0)

    def embed_input(self, sigma: torch.Tensor) -> torch.Tensor:
        return self.t(sigma)

    def loss_weight(self, sigma: torch.Tensor) -> torch.Tensor:
        return (1.0 + sigma) ** 2 / sigma ** 2

    def training_sigma(self, b: int, latent_frames: int, device, generator=None) -> torch.Tensor:
        """log sigma ~ N(p_mean, p_std), times sqrt(latent frames of the clip)."""
        return super().training_sigma(b, latent_frames, device, generator) * math.sqrt(latent_frames)


NOISE = {"edm": EDMNoise, "cosmos_rf": CosmosRFNoise}


def build_noise(cfg: VideoConfig) -> EDMNoise:
    """The noise conditioning named by ``cfg.noise`` (validated by the config)."""
    return NOISE[cfg.noise](cfg)


def denoising_loss(noise: EDMNoise, denoised, target, sigma) -> torch.Tensor:
    """Weighted x0 MSE per sample, averaged: the video expert's training loss for either kind."""
    per = ((denoised.float() - target.float()) ** 2).flatten(1).mean(1)
    return (noise.loss_weight(sigma.float()) * per).mean()
