"""Write a run's episodes as a training dataset: the recorder behind ``deva-bench record``."""
from __future__ import annotations

from pathlib import Path

from deva_bench.datasets.npz import EpisodeBuffer, episode_filename, write_index

class DatasetRecorder:
    """A runner recorder (start_episode / log_step / end_episode) writing one npz per episode.

    ``keep``: ``"success"`` (successful episodes only) or ``"all"``; episodes with an error never."""

    def __init__(self, directory: Path, keep: str = "success"):
        self.directory, self.keep = Path(directory), keep
        self.entries: list[dict] = []
        self._buf = self._key = None

    def start_episode(self, key, info, first_obs) -> None:
        self._key, self._buf = key, EpisodeBuffer(first_obs)

    def log_step(self, t, obs, action, reward, info) -> None:
        self._buf.add(obs, action, reward, bool(info.get("success", False)))

    def end_episode(self, result) -> None:
        buf, self._buf = self._buf, None
        if buf is None or result.error or (self.keep == "success" and not result.success):
            return
        name = episode_filename(result.key)
        buf.write(self.directory / name)
        self.entries.append({"file": name, "key": result.key.to_dict(), "success": bool(result.success),
                             "steps": len(buf.actions), "instruction": str(buf.obs[0].get("instruction", ""))})

    def write_index(self, directory: Path, protocols, policy) -> Path:
        """``dataset.json`` for the episodes written so far (suites' cameras, resolution, state layout)."""
        meta = {"suites": [p.name for p in protocols], "policy": policy, "keep": self.keep,
                "cameras": {p.name: list(p.cameras) for p in protocols},
                "resolution": {p.name: list(p.resolution) for p in protocols},
                "state_layout": {p.name: p.options.get("state_layout") for p in protocols}}
        return write_index(directory, meta, self.entries)
