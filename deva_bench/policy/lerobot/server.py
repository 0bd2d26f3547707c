"""``--policy lerobot_local``: a LeRobot pretrained-policy folder run in this process by lerobot itself.

This is what ``deva-bench serve`` runs inside the LeRobot venv for ``--policy lerobot``; it needs
torch and lerobot importable (it never runs in the project venv). Loading and inference follow
lerobot's own code paths: ``PreTrainedConfig.from_pretrained`` + ``get_policy_class(type).from_pretrained``
(any type lerobot knows: diffusion, act, smolvla, pi0, ...), ``make_pre_post_processors`` from the
folder's ``policy_preprocessor.json`` / ``policy_postprocessor.json`` (normalisation statistics), then per
step as lerobot's ``SyncInferenceEngine``: ``prepare_observation_for_inference`` -> preprocessor ->
``select_action`` -> postprocessor. ``select_action`` keeps the policy's own action queue
(``n_action_steps``) and observation history, so each call returns one action (chunk of 1) and every
slot has its own copy of the policy and processors; ``reset`` clears that slot's copy.

lerobot's samplers (Diffusion Policy's noise, ...) draw from torch's global RNG; every ``act`` of a
slot reseeds it (inside ``torch.random.fork_rng``, so nothing else's draws move) from the episode key
and the slot's call count: the same episode gives the same actions in any slot, after anything.
"""
from __future__ import annotations

import copy
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from deva_bench.errors import UsageError
from deva_bench.policy.base import EpisodeInfo, Policy
from deva_bench.policy.baselines import episode_seed
from deva_bench.policy.lerobot.features import STATE_KEY, read_features
from deva_bench.policy.lerobot.venv import SETUP_SCRIPT

PREPROCESSOR_FILE = "policy_preprocessor.json"


def _import_lerobot():
    try:
        import lerobot
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        from lerobot.policies.utils import prepare_observation_for_inference
    except ImportError as e:
        raise UsageError(f"lerobot is not importable in {sys.executable} ({e}); run LeRobot policies with "
                         f"--policy lerobot (the venv of {SETUP_SCRIPT})") from None
    return lerobot, torch, PreTrainedConfig, get_policy_class, make_pre_post_processors, prepare_observation_for_inference


class LeRobotLocalPolicy(Policy):
    """The LeRobot policy in folder ``path`` on torch ``device``; ``cameras`` as for :func:`read_features`;
    ``threads``: torch intra-op threads (None: torch's default)."""

    def __init__(self, path: str | None = None, device: str = "cpu", cameras: Mapping[str, str] | None = None,
                 threads: int | None = None):
        if not path:
            raise UsageError("policy 'lerobot_local' needs --policy-arg path=DIR (a folder saved by lerobot's save_pretrained)")
        self.features = read_features(path, cameras)
        self.spec = self.features.spec()
        self.path = str(Path(str(path)).expanduser().resolve())
        lerobot, torch, PreTrainedConfig, get_policy_class, make_processors, self._prepare = _import_lerobot()
        self._torch, self.lerobot_version = torch, lerobot.__version__
        if threads:
            torch.set_num_threads(int(threads))
        self.device = torch.device(device)
        try:
            cfg = PreTrainedConfig.from_pretrained(self.path)
            cfg.device = str(self.device)
            policy = get_policy_class(cfg.type).from_pretrained(self.path, config=cfg)
        except (OSError, ValueError, KeyError, RuntimeError) as e:
            raise UsageError(f"lerobot cannot load the policy in {self.path}: {type(e).__name__}: "
                             f"{str(e).splitlines()[0] if str(e) else ''}") from None
        policy.to(self.device).eval()
        self.normalization = (Path(self.path) / PREPROCESSOR_FILE).is_file()
        pre, post = make_processors(cfg, pretrained_path=self.path if self.normalization else None,
                                    preprocessor_overrides={"device_processor": {"device": str(self.device)}})
        self._base = (policy, pre, post)
        self._slots: dict[int, tuple[Any, Any, Any]] = {}
        self._draws: dict[int, list[int]] = {}     # slot -> [episode seed, act calls so far]

    def _slot(self, slot: int):
        if slot not in self._slots:
            self._slots[slot] = self._base if not self._slots else copy.deepcopy(self._base)
        return self._slots[slot]

    def reset(self, slot: int, episode: EpisodeInfo) -> None:
        for part in self._slot(slot):
            part.reset()
        self._draws[slot] = [episode_seed(episode, "lerobot"), 0]

    @contextmanager
    def _seeded(self, slot: int):
        """torch's RNG seeded from ``slot``'s episode and call count for one ``act``, then restored."""
        draws = self._draws.setdefault(slot, [0, 0])
        seed = int(np.random.SeedSequence(draws).generate_state(1, np.uint64)[0] >> 1)
        draws[1] += 1
        cuda = [self.device.index or 0] if self.device.type == "cuda" else []
        with self._torch.random.fork_rng(devices=cuda):
            self._torch.manual_seed(seed)
            yield

    def _observation(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        out = {key: np.array(obs["images"][cam], dtype=np.uint8) for key, cam in self.features.cameras.items()}
        if self.features.state_dim is not None:
            out[STATE_KEY] = np.array(obs["state"], dtype=np.float32)
        return out

    def act(self, slots: Sequence[int], observations: Sequence[Mapping[str, Any]]) -> list[np.ndarray]:
        chunks = []
        for slot, obs in zip(slots, observations):
            policy, pre, post = self._slot(slot)
            with self._seeded(slot), self._torch.inference_mode():
                batch = self._prepare(self._observation(obs), self.device, str(obs.get("instruction") or ""))
                action = post(policy.select_action(pre(batch)))
            chunks.append(action.reshape(1, -1).float().cpu().numpy())
        return chunks

    def identity(self) -> dict[str, Any]:
        return {**super().identity(), "path": self.path, "policy_type": self.features.policy_type,
                "cameras": self.features.cameras, "lerobot": self.lerobot_version,
                "torch": self._torch.__version__, "device": str(self.device), "normalization": self.normalization}
