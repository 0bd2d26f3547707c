"""noise: sensor corruption of camera images at reset and every step.

One corruption kind per episode (gaussian noise, gaussian blur, motion blur, fog, JPEG), drawn
from the key; the level sets its severity. Applied to third-person cameras by default (to every
camera with ``cameras="all"``). Per-step randomness (gaussian noise) comes from the episode's
generator, so the same key and trajectory give the same pixels.

Lazy rendering (issue 14): a step whose observation nobody reads arrives without ``images``; the
wrapper then draws that frame's noise anyway and throws it away (:func:`skip_frame`), so the
generator is at the same point at every frame that IS rendered: the pixels a policy reads are
bit-identical to rendering (and corrupting) every frame.
"""
from __future__ import annotations

import io
import math

import gymnasium as gym
import numpy as np

from deva_bench.perturb.base import episode_level, record
from deva_bench.perturb.draw import rng_for
from deva_bench.perturb.ranges import NOISE, NOISE_KINDS

WRIST_MARKERS = ("eye_in_hand", "wrist")


def frame_draw(p: dict, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray | None:
    """The random draw corruption ``p`` takes from the episode's generator for one frame of
    ``shape`` (gaussian noise: its noise; the other kinds draw nothing per frame: None)."""
    return rng.normal(0.0, p["sigma"], shape) if p["kind"] == "gaussian_noise" else None


def skip_frame(p: dict, shapes, rng: np.random.Generator) -> None:
    """Advance ``rng`` past one unrendered frame (one draw per corrupted camera of ``shapes``)."""
    for shape in shapes:
        frame_draw(p, shape, rng)


def gaussian_noise(img: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    noise = frame_draw({"kind": "gaussian_noise", "sigma": sigma}, img.shape, rng)
    return np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)


def _kernel_1d(sigma: float) -> np.ndarray:
    r = max(1, int(math.ceil(3 * sigma)))
    x = np.arange(-r, r + 1, dtype=np.float32)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _convolve_axis(img: np.ndarray, k: np.ndarray, axis: int) -> np.ndarray:
    r = len(k) // 2
    pad = [(0, 0)] * img.ndim
    pad[axis] = (r, r)
    p = np.pad(img, pad, mode="edge")
    out = np.zeros_like(img, dtype=np.float32)
    n = img.shape[axis]
    for i, w in enumerate(k):
        out += w * np.take(p, range(i, i + n), axis=axis)
    return out


def gaussian_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    k = _kernel_1d(sigma)
    out = _convolve_axis(_convolve_axis(img.astype(np.float32), k, 0), k, 1)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def motion_blur(img: np.ndarray, length: float, angle_rad: float) -> np.ndarray:
    """Average of the image shifted along a line of ``length`` pixels at ``angle_rad``."""
    n = max(2, int(round(length)))
    src = img.astype(np.float32)
    h, w = img.shape[:2]
    p = n
    padded = np.pad(src, ((p, p), (p, p), (0, 0)), mode="edge")
    acc = np.zeros_like(src)
    for t in range(-(n // 2), n - n // 2):  # n integer steps along the line, centred
        dy, dx = int(round(t * math.sin(angle_rad))), int(round(t * math.cos(angle_rad)))
        acc += padded[p + dy:p + dy + h, p + dx:p + dx + w]
    return np.clip(acc / n + 0.5, 0, 255).astype(np.uint8)


def fog(img: np.ndarray, strength: float, field: np.ndarray) -> np.ndarray:
    """Blend towards a light grey haze modulated by a smooth field in [0, 1], denser at the top."""
    h, w = img.shape[:2]
    ys = np.linspace(1.0, 0.4, h)[:, None]
    a = np.clip(strength * (0.6 + 0.4 * _upsample(field, h, w)) * ys, 0.0, 0.95)[..., None]
    haze = np.array([215.0, 218.0, 222.0], dtype=np.float32)
    return np.clip(img.astype(np.float32) * (1 - a) + haze * a + 0.5, 0, 255).astype(np.uint8)


def jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality))
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB")).copy()


def _upsample(g: np.ndarray, h: int, w: int) -> np.ndarray:
    ys, xs = np.linspace(0, g.shape[0] - 1, h), np.linspace(0, g.shape[1] - 1, w)
    y0 = np.floor(ys).astype(int).clip(0, g.shape[0] - 2)
    x0 = np.floor(xs).astype(int).clip(0, g.shape[1] - 2)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    a, b, c, d = g[y0][:, x0], g[y0][:, x0 + 1], g[y0 + 1][:, x0], g[y0 + 1][:, x0 + 1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def draw_noise(rng: np.random.Generator, level: int) -> dict:
    """The episode's corruption: kind and severity parameters (sizes at 256 px)."""
    kind = NOISE_KINDS[int(rng.integers(len(NOISE_KINDS)))]
    i = level - 1
    p: dict = {"kind": kind}
    if kind == "gaussian_noise":
        p["sigma"] = NOISE["gaussian_noise_sigma"][i]
    elif kind == "gaussian_blur":
        p["sigma_px_at_256"] = NOISE["gaussian_blur_sigma_px"][i]
    elif kind == "motion_blur":
        p["length_px_at_256"] = NOISE["motion_blur_length_px"][i]
        p["angle_rad"] = float(rng.uniform(0, math.pi))
    elif kind == "fog":
        p["strength"] = NOISE["fog_strength"][i]
        p["field_seed"] = int(rng.integers(2**31))
    else:
        p["quality"] = int(100 - NOISE["jpeg_badness"][i])
    return p


def corrupt(img: np.ndarray, p: dict, rng: np.random.Generator) -> np.ndarray:
    scale = img.shape[0] / 256.0
    kind = p["kind"]
    if kind == "gaussian_noise":
        return gaussian_noise(img, p["sigma"], rng)
    if kind == "gaussian_blur":
        return gaussian_blur(img, max(0.3, p["sigma_px_at_256"] * scale))
    if kind == "motion_blur":
        return motion_blur(img, p["length_px_at_256"] * scale, p["angle_rad"])
    if kind == "fog":
        field = np.random.default_rng(p["field_seed"]).random((6, 6))
        return fog(img, p["strength"], field)
    return jpeg(img, p["quality"])


class NoisePerturbation(gym.ObservationWrapper):
    axis = "noise"

    def __init__(self, env: gym.Env, protocol, cameras: str = "third_person"):
        super().__init__(env)
        self.protocol = protocol
        self.camera_scope = cameras
        self._params: dict | None = None
        self._rng: np.random.Generator | None = None
        self._shapes: list[tuple[int, ...]] = []  # of the corrupted cameras' frames, in draw order

    def reset(self, *, seed=None, options=None):
        hit = episode_level(options, self.axis)
        self._params = None
        if hit is not None:
            key, level = hit
            self._rng = rng_for(key, self.axis, level)
            self._params = draw_noise(self._rng, level)
        obs, info = super().reset(seed=seed, options=options)
        if hit is not None:
            record(info, self.axis, hit[1], {**self._params, "cameras": self._cameras(obs)})
        return obs, info

    def observation(self, observation):
        if self._params is None:
            return observation
        if "images" not in observation:  # not rendered (lazy rendering): draw as if it had been
            skip_frame(self._params, self._shapes, self._rng)
            return observation
        images = dict(observation["images"])
        cams = self._cameras(observation)
        self._shapes = [images[cam].shape for cam in cams]
        for cam in cams:
            images[cam] = corrupt(images[cam], self._params, self._rng)
        return {**observation, "images": images}

    def _cameras(self, observation) -> list[str]:
        cams = list(observation.get("images", {}))
        if self.camera_scope == "all":
            return cams
        return [c for c in cams if not any(m in c for m in WRIST_MARKERS)]
