"""Checks of what a client sends, against the served policy's spec (clear one-line errors)."""
from __future__ import annotations

import math
import numbers
from typing import Any, Mapping

import numpy as np

from deva_bench.policy.base import EpisodeInfo, PolicySpec
from deva_bench.policy.remote.errors import FrameError
from deva_bench.policy.remote.mapping import ObservationMapping

SCALARS = (str, int, float, bool, type(None), np.generic)


def _integer(key: str, name: str, value: Any) -> int:
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    raise FrameError(f"bad {key!r}: {name!r} must be an integer, got {value!r:.60}")


def _text(key: str, name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise FrameError(f"bad {key!r}: {name!r} must be a string, got {type(value).__name__}")
    return value


def episode_info(key: str, value: Any) -> EpisodeInfo:
    """The ``EpisodeInfo`` a client sent under ``key`` (what ``RemotePolicy.reset`` sends): ints for
    task/seed/episode (NaN/inf refused), strings for the names, ``extra`` a flat map of scalars."""
    if not isinstance(value, Mapping):
        raise FrameError(f"bad {key!r}: expected a map")
    missing = [n for n in ("suite", "task", "seed", "episode") if n not in value]
    if missing:
        raise FrameError(f"bad {key!r}: missing {', '.join(missing)}")
    extra = value.get("extra") or {}
    if not isinstance(extra, Mapping) or not all(isinstance(k, str) and isinstance(v, SCALARS)
                                                 for k, v in extra.items()):
        raise FrameError(f"bad {key!r}: 'extra' must be a map of names to numbers/strings")
    return EpisodeInfo(suite=_text(key, "suite", value["suite"]), task=_integer(key, "task", value["task"]),
                       task_name=_text(key, "task_name", value.get("task_name", "")),
                       instruction=_text(key, "instruction", value.get("instruction", "")),
                       seed=_integer(key, "seed", value["seed"]), episode=_integer(key, "episode", value["episode"]),
                       variant=_text(key, "variant", value.get("variant", "")), extra=dict(extra))


def check_wire_keys(wire: Mapping[str, Any], mapping: ObservationMapping) -> None:
    """A wire key outside ``mapping`` may not name what the mapping builds (e.g. ``images`` sent
    beside ``observation/image`` under the openpi mapping)."""
    if mapping.passthrough:
        return
    mapped = {f.key for f in mapping.fields}
    built = {f.source[0]: f for f in mapping.fields}
    for key in wire:
        if key not in mapped and key in built:
            f = built[key]
            raise FrameError(f"bad observation: wire key {key!r} collides with mapping {mapping.name!r}, "
                             f"which builds {'.'.join(f.source)!r} from {f.key!r}")


def check_observation(obs: Mapping[str, Any], spec: PolicySpec) -> None:
    """``images``: dict of HxWx3 uint8 (the spec's cameras and size, if it names them);
    ``state``: 1-D numeric (``state_dim`` long if declared); ``instruction``: str. Other keys pass."""
    images = obs.get("images")
    if images is not None or spec.cameras:
        if not isinstance(images, Mapping):
            raise FrameError(f"bad observation: 'images' must be a map of camera -> image (keys sent: {sorted(obs)})")
        missing = [c for c in spec.cameras if c not in images]
        if missing:
            raise FrameError(f"bad observation: missing camera(s) {missing}; policy needs {list(spec.cameras)}")
        for cam, img in images.items():
            if not isinstance(img, np.ndarray):
                raise FrameError(f"bad observation: images[{cam!r}] is {type(img).__name__}, expected an ndarray")
            if img.dtype != np.uint8:
                raise FrameError(f"bad observation: images[{cam!r}] has dtype {img.dtype}, expected uint8")
            if img.ndim != 3 or img.shape[2] != 3:
                raise FrameError(f"bad observation: images[{cam!r}] has shape {img.shape}, expected (H, W, 3)")
            if spec.image_size is not None and tuple(img.shape[:2]) != tuple(spec.image_size):
                raise FrameError(f"bad observation: images[{cam!r}] is {img.shape[:2]}, policy expects {tuple(spec.image_size)}")
    if "state" in obs:
        s = obs["state"]
        if not isinstance(s, np.ndarray) or s.dtype.kind not in "iuf" or s.ndim != 1:
            raise FrameError(f"bad observation: 'state' must be a 1-D numeric array, got "
                             f"{getattr(s, 'dtype', type(s).__name__)} {getattr(s, 'shape', '')}")
        if spec.state_dim is not None and s.shape[0] != spec.state_dim:
            raise FrameError(f"bad observation: 'state' has {s.shape[0]} values, policy expects {spec.state_dim}")
    if "instruction" in obs and not isinstance(obs["instruction"], str):
        raise FrameError(f"bad observation: 'instruction' must be a string, got {type(obs['instruction']).__name__}")
