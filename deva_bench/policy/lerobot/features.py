"""What a LeRobot pretrained-policy folder needs and gives, read from its ``config.json`` alone.

A folder saved by lerobot's ``save_pretrained`` holds ``config.json`` (with ``type``,
``input_features`` and ``output_features``: ``{key: {"type": VISUAL|STATE|ENV|..., "shape": [...]}}``)
and ``model.safetensors``. Visual features (``[3, H, W]``) come from suite cameras: by default
``observation.images.<camera>`` from camera ``<camera>``; ``cameras={feature: camera}`` names others
(e.g. ``observation.image``). ``observation.state`` comes from the suite's ``state``; the language
``task`` from the instruction. Anything else is a one-line error.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from deva_bench.errors import UsageError
from deva_bench.policy.base import PolicySpec

IMAGES_PREFIX = "observation.images."
STATE_KEY = "observation.state"
ACTION_KEY = "action"
REQUIRED_FILES = ("config.json", "model.safetensors")


@dataclass(frozen=True)
class LeRobotFeatures:
    """The policy's inputs as suite observations: ``cameras`` maps each visual feature to a suite camera."""

    policy_type: str
    cameras: dict[str, str]          # feature key -> suite camera
    image_size: tuple[int, int] | None
    state_dim: int | None
    action_dim: int

    def spec(self) -> PolicySpec:
        # chunk_length 1: lerobot's own select_action keeps the action queue (n_action_steps)
        return PolicySpec(action_dim=self.action_dim, cameras=tuple(dict.fromkeys(self.cameras.values())),
                          image_size=self.image_size, state_dim=self.state_dim, chunk_length=1)


def _shape(key: str, feat: Any, where: str) -> list[int]:
    shape = feat.get("shape") if isinstance(feat, Mapping) else None
    if not isinstance(shape, list) or not all(isinstance(v, int) and v > 0 for v in shape):
        raise UsageError(f"{where}: feature {key!r} has no valid 'shape' ({feat!r})")
    return shape


def read_features(path: str | Path, cameras: Mapping[str, str] | None = None) -> LeRobotFeatures:
    """The spec of the LeRobot policy in folder ``path``; UsageError naming what is missing or unsupported."""
    folder = Path(str(path)).expanduser()
    where = f"lerobot policy {str(folder)!r}"
    if not folder.is_dir():
        raise UsageError(f"{where}: no such folder (give --policy-arg path=DIR, a folder saved by lerobot's save_pretrained)")
    missing = [f for f in REQUIRED_FILES if not (folder / f).is_file()]
    if missing:
        raise UsageError(f"{where}: missing {', '.join(missing)} (a LeRobot pretrained-policy folder has {' + '.join(REQUIRED_FILES)})")
    try:
        cfg = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{where}: config.json is not readable JSON ({e})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("type"), str):
        raise UsageError(f"{where}: config.json has no policy 'type' (diffusion, act, smolvla, pi0, ...)")
    inputs, outputs = cfg.get("input_features"), cfg.get("output_features")
    if not isinstance(inputs, dict) or not isinstance(outputs, dict) or ACTION_KEY not in outputs:
        raise UsageError(f"{where}: config.json needs 'input_features' and 'output_features' with {ACTION_KEY!r}")
    if cameras is not None and not (isinstance(cameras, Mapping) and all(isinstance(v, str) for v in cameras.values())):
        raise UsageError(f"{where}: cameras must map feature key -> suite camera, got {cameras!r}")
    given = dict(cameras or {})
    unknown = sorted(set(given) - set(inputs))
    if unknown:
        raise UsageError(f"{where}: cameras names feature(s) {unknown} the policy does not have (inputs: {sorted(inputs)})")
    cams: dict[str, str] = {}
    sizes: set[tuple[int, int]] = set()
    state_dim = None
    for key, feat in inputs.items():
        kind = feat.get("type") if isinstance(feat, Mapping) else None
        shape = _shape(key, feat, where)
        if kind == "VISUAL":
            if len(shape) != 3 or shape[0] != 3:
                raise UsageError(f"{where}: image feature {key!r} has shape {shape}, expected [3, H, W]")
            cam = given.get(key) or (key[len(IMAGES_PREFIX):] if key.startswith(IMAGES_PREFIX) else None)
            if not cam:
                raise UsageError(f"{where}: image feature {key!r} needs a camera: --policy-arg 'cameras={{{key}: CAMERA}}'")
            cams[key] = cam
            sizes.add((shape[1], shape[2]))
        elif key == STATE_KEY and kind == "STATE" and len(shape) == 1:
            state_dim = shape[0]
        else:
            raise UsageError(f"{where}: input feature {key!r} ({kind}, shape {shape}) has no deva-bench source "
                             f"(supported: VISUAL images, {STATE_KEY} as a 1-D STATE)")
    if len(sizes) > 1:
        raise UsageError(f"{where}: image features of different sizes {sorted(sizes)} are not supported")
    action = _shape(ACTION_KEY, outputs[ACTION_KEY], where)
    if len(action) != 1:
        raise UsageError(f"{where}: action feature has shape {action}, expected [action_dim]")
    return LeRobotFeatures(policy_type=cfg["type"], cameras=cams, image_size=next(iter(sizes), None),
                           state_dim=state_dim, action_dim=action[0])
