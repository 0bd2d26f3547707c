"""Write a run's episodes as a training dataset: the recorder behind ``deva-bench record``."""
from __future__ import annotations

from pathlib import Path

from deva_bench.datasets.metadata import combine, episode_guidance, guidance_summary, suite_metadata
from deva_bench.datasets.npz import EpisodeBuffer, episode_filename, save_arrays, write_index


class DatasetRecorder:
    """A runner recorder (start_episode / log_step / end_episode) writing one npz per episode, with
    guidance targets where the observations carry ``obs["guidance"]`` (datasets/probe.py).

    ``keep``: ``"success"`` (successful episodes only) or ``"all"``; episodes with an error never.
    ``protocols``: the recorded suites by name (for the metadata; optional)."""

    def __init__(self, directory: Path, keep: str = "success", protocols: dict | None = None):
        self.directory, self.keep = Path(directory), keep
        self.protocols = dict(protocols or {})
        self.entries: list[dict] = []
        self.suite_meta: dict[str, dict] = {}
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
        arrays = buf.arrays()
        save_arrays(self.directory / name, arrays)
        suite = result.key.suite
        if suite in self.protocols and suite not in self.suite_meta and len(buf.actions):
            self.suite_meta[suite] = suite_metadata(self.protocols[suite], arrays)
        cams = [k[len("images_"):] for k in arrays if k.startswith("images_")]
        self.entries.append({"file": name, "key": result.key.to_dict(), "success": bool(result.success),
                             "steps": len(buf.actions), "instruction": str(buf.obs[0].get("instruction", "")),
                             "guidance": episode_guidance(arrays, cams)})

    def write_index(self, directory: Path, protocols, policy) -> Path:
        """``dataset.json`` for the episodes written so far: the suites' cameras, resolution, state
        layout, and the ``metadata`` dict training reads (datasets/metadata.py)."""
        for p in protocols:
            self.protocols.setdefault(p.name, p)
        meta = {"suites": [p.name for p in protocols], "policy": policy, "keep": self.keep,
                "cameras": {p.name: list(p.cameras) for p in protocols},
                "resolution": {p.name: list(p.resolution) for p in protocols},
                "state_layout": {p.name: p.options.get("state_layout") for p in protocols},
                "metadata": combine(self.suite_meta, guidance_summary([e["guidance"] for e in self.entries]))}
        return write_index(directory, meta, self.entries)
