"""The shared part of every axis wrapper: is this episode's variant mine, draw, record."""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from deva_bench.perturb.draw import rng_for
from deva_bench.perturb.variants import parse_variant
from deva_bench.types import plain


def episode_level(options: dict[str, Any] | None, axis: str) -> tuple[dict[str, Any], int] | None:
    """(episode key dict, level) when the episode's variant names ``axis``; else None."""
    key = (options or {}).get("episode_key") or {}
    parsed = parse_variant(key.get("variant", "") or "")
    if parsed is None or parsed[0] != axis:
        return None
    return key, parsed[1]


def record(info: dict[str, Any], axis: str | None, level: int, params: dict[str, Any] | None) -> None:
    """``info["episode_extra"]["perturbation"] = {"axis", "level", "params"}`` (None for the control)."""
    extra = dict(info.get("episode_extra") or {})
    extra["perturbation"] = None if axis is None else {"axis": axis, "level": int(level), "params": plain(params, digits=6)}
    info["episode_extra"] = extra


class SceneWrapper(gym.Wrapper):
    """An axis that changes the simulated scene once, after every reset (LIBERO rebuilds its model
    on each reset, so nothing carries over). Subclasses implement ``perturb``."""

    axis = ""
    changes_state = False  # True: the physics state changes, so the whole observation is re-read

    def __init__(self, env: gym.Env, protocol, cameras: str = "third_person"):
        super().__init__(env)
        self.protocol = protocol
        self.camera_scope = cameras

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        hit = episode_level(options, self.axis)
        if hit is None:
            return obs, info
        key, level = hit
        from deva_bench.perturb.support import scene_for

        scene = scene_for(self.env, self.protocol, self.axis)
        params = self.perturb(scene, rng_for(key, self.axis, level), level)
        fresh = scene.refresh()
        # visual axes take only the re-rendered images: the state observation stays exactly as reset gave it
        obs = fresh if self.changes_state else {**obs, "images": fresh["images"]}
        record(info, self.axis, level, params)
        return obs, info

    def perturb(self, scene, rng: np.random.Generator, level: int) -> dict[str, Any]:
        raise NotImplementedError
