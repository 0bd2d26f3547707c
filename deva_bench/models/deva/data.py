"""Episodes as one ``.npz`` file each (numpy only; loaded with ``allow_pickle=False``).

Keys of an episode file (T steps; see docs/deva.md):

- ``images_<camera>``  uint8 (T, H, W, 3), one per camera (names as the suite's cameras)
- ``actions``          float32 (T, A)
- ``state``            float32 (T, S)
- ``instruction``      str (a 0-d unicode array)
- optional ``affordance_<camera>`` float (T, H, W) in [0, 1] (contact heatmaps)
- optional ``depth_<camera>``      float (T, H, W) in metres (<= 0 or non-finite = invalid)

This is the layout :mod:`deva_bench.datasets.npz` writes (``deva-bench record``, or
``write_episode`` from arrays); its extra keys (reward, success, sim_obs) are ignored here, as are
``dataset.json`` and ``*.tmp.npz`` files.

:class:`EpisodeDataset` tiles the cameras into the config's frame and cuts training samples:
the frame at t plus ``future_frames`` frames every ``stride`` steps, the action chunk
a[t : t + chunk] (padded with the last action; with ``delta_dims`` those dims relative to the
state at t, the paper's YAM mask) and the state at t. Normalisation: ``norm`` ``minmax``
(symmetric translation dims 0-2 for actions) or ``percentile`` (1st / 99th, actions and states).
:func:`dataset_spec` reads what a directory holds (cameras, dims) for a fresh config.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deva_bench.datasets import npz
from deva_bench.errors import UsageError
from deva_bench.models.deva.normalize import Normalizer
from deva_bench.models.deva.tiling import tile

REQUIRED = ("actions", "state", "instruction")


def read_episode(path: Path, cameras: tuple[str, ...]) -> dict:
    """Load and check one episode file; UsageError naming the file and the missing key."""
    try:
        data = npz.read_episode(path)
    except (OSError, ValueError) as e:
        raise UsageError(f"{path}: not a readable npz episode ({e})") from None
    need = list(REQUIRED) + [f"images_{c}" for c in cameras]
    missing = [k for k in need if k not in data]
    if missing:
        have = sorted(k for k in data if k.startswith("images_"))
        raise UsageError(f"{path}: missing {missing[0]!r} (episode has {have or 'no images'}; "
                         f"config wants cameras {list(cameras)})")
    t = len(data["actions"])
    for k, v in data.items():
        if k != "instruction" and len(v) != t:
            raise UsageError(f"{path}: {k!r} has {len(v)} steps, actions has {t}")
    return data


@dataclass
class Sample:
    frames: np.ndarray          # (1+F, H, W, 3) uint8
    actions: np.ndarray         # (chunk, A) normalised
    state: np.ndarray           # (S,) normalised
    instruction: str
    affordance: np.ndarray | None   # (1+F, H, W) in [0, 1]
    depth: np.ndarray | None        # (1+F, H, W) in [0, 1] (divided by depth_scale)
    depth_valid: np.ndarray | None


class EpisodeDataset:
    """All episodes of a directory (``*.npz``), tiled and indexed by (episode, t)."""

    def __init__(self, directory: Path, cameras: tuple[str, ...], layout: str, size: tuple[int, int],
                 future_frames: int, stride: int, chunk: int, norm: str = "minmax",
                 delta_dims: list[int] | tuple[int, ...] = ()):
        files = sorted(f for f in Path(directory).glob("*.npz") if not f.name.endswith(".tmp.npz"))
        if not files:
            raise UsageError(f"no episodes (*.npz) in {directory}; see docs/deva.md for the format")
        self.future, self.stride, self.chunk, self.delta_dims = future_frames, stride, chunk, list(delta_dims)
        self.episodes = []
        for f in files:
            ep = read_episode(f, cameras)
            if len(ep["actions"]) == 0:
                continue
            tiled = {"frames": np.stack([tile([ep[f"images_{c}"][i] for c in cameras], layout, size)
                                         for i in range(len(ep["actions"]))])}
            for prefix in ("affordance", "depth"):
                if all(f"{prefix}_{c}" in ep for c in cameras):
                    tiled[prefix] = np.stack([tile([ep[f"{prefix}_{c}"][i].astype(np.float32) for c in cameras],
                                                   layout, size) for i in range(len(ep["actions"]))])
            tiled.update(actions=ep["actions"], state=ep["state"], instruction=ep["instruction"])
            self.episodes.append(tiled)
        if not self.episodes:
            raise UsageError(f"all episodes in {directory} are empty")
        self.index = [(e, t) for e, ep in enumerate(self.episodes) for t in range(len(ep["actions"]))]
        self.has_affordance = all("affordance" in ep for ep in self.episodes)
        self.has_depth = all("depth" in ep for ep in self.episodes)
        self.files = [f for f in files]
        self.action_norm = Normalizer.fit(np.concatenate([self._chunk_rows(ep) for ep in self.episodes]), mode=norm)
        self.state_norm = Normalizer.fit(np.concatenate([ep["state"] for ep in self.episodes]), mode=norm, symmetric=())
        self.depth_scale = 1.0
        if self.has_depth:
            d = np.concatenate([ep["depth"].ravel() for ep in self.episodes])
            d = d[np.isfinite(d) & (d > 0)]
            self.depth_scale = float(np.percentile(d, 99)) if d.size else 1.0

    def _chunk_rows(self, ep) -> np.ndarray:
        """Every action the samples of ``ep`` hold (relative on the delta dims), as rows to fit on."""
        if not self.delta_dims:
            return ep["actions"]
        n = len(ep["actions"])
        idx = np.minimum(np.arange(n)[:, None] + np.arange(self.chunk)[None], n - 1)
        rows = ep["actions"][idx].astype(np.float64)
        rows[..., self.delta_dims] -= ep["state"][:, None, self.delta_dims]
        return rows.reshape(-1, rows.shape[-1])

    def split(self, fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
        """(train, held-out) sample indices: ``fraction`` of the episodes (at least one when there
        are two or more) held out, chosen by ``seed``."""
        n = len(self.episodes)
        k = 0 if n < 2 or fraction <= 0 else min(n - 1, max(1, int(round(fraction * n))))
        held = set(np.random.default_rng(seed).permutation(n)[:k].tolist())
        train = [i for i, (e, _) in enumerate(self.index) if e not in held]
        return train, [i for i, (e, _) in enumerate(self.index) if e in held]

    def __len__(self) -> int:
        return len(self.index)

    def stats(self) -> dict:
        """What inference needs to undo the normalisation (stored in the checkpoint)."""
        return {"action_norm": self.action_norm.to_dict(), "state_norm": self.state_norm.to_dict(),
                "depth_scale": self.depth_scale}

    def sample(self, i: int) -> Sample:
        e, t = self.index[i]
        ep = self.episodes[e]
        n = len(ep["actions"])
        times = [min(t + k * self.stride, n - 1) for k in range(self.future + 1)]
        acts = ep["actions"][[min(t + k, n - 1) for k in range(self.chunk)]].astype(np.float64)
        if self.delta_dims:
            acts[:, self.delta_dims] -= ep["state"][t][self.delta_dims]
        aff = ep["affordance"][times].clip(0, 1) if self.has_affordance else None
        depth = valid = None
        if self.has_depth:
            raw = ep["depth"][times]
            valid = (np.isfinite(raw) & (raw > 0)).astype(np.float32)
            depth = np.where(valid > 0, np.nan_to_num(raw) / self.depth_scale, 0.0).clip(0, 1).astype(np.float32)
        return Sample(frames=ep["frames"][times], actions=self.action_norm.normalize(acts),
                      state=self.state_norm.normalize(ep["state"][t]), instruction=ep["instruction"],
                      affordance=aff, depth=depth, depth_valid=valid)


def dataset_spec(directory: Path) -> dict:
    """What the episodes in ``directory`` hold: ``cameras``, ``action_dim``, ``state_dim`` and
    ``layout`` (or None). From ``dataset.json``'s ``metadata`` when ``deva-bench record`` wrote one
    (checked against the arrays; suites that disagree on a field are a one-line error), else from
    the arrays (cameras: the sorted ``images_*`` keys, or ``dataset.json``'s camera order)."""
    import json

    directory = Path(directory)
    files = sorted(f for f in directory.glob("*.npz") if not f.name.endswith(".tmp.npz"))
    if not files:
        raise UsageError(f"no episodes (*.npz) in {directory}; see docs/deva.md for the format")
    try:
        with np.load(files[0], allow_pickle=False) as z:
            keys = list(z.files)
            dims = {k: (z[k].shape[1] if z[k].ndim == 2 else None) for k in ("actions", "state") if k in z.files}
    except (OSError, ValueError) as e:
        raise UsageError(f"{files[0]}: not a readable npz episode ({e})") from None
    missing = [k for k in ("actions", "state") if dims.get(k) is None]
    if missing:
        raise UsageError(f"{files[0]}: no 2-D {missing[0]!r} array (T, dim)")
    have = sorted(k[len("images_"):] for k in keys if k.startswith("images_"))
    spec = {"cameras": have, "action_dim": int(dims["actions"]), "state_dim": int(dims["state"]), "layout": None}
    index = directory / "dataset.json"
    doc = {}
    if index.is_file():
        try:
            doc = json.loads(index.read_text())
        except (OSError, ValueError) as e:
            raise UsageError(f"{index}: not a readable dataset index ({e})") from None
    meta = doc.get("metadata") if isinstance(doc, dict) else None
    if isinstance(meta, dict):
        for key in ("cameras", "layout", "action_dim", "state_dim"):
            if key in meta and meta[key] is None and meta.get("per_suite"):
                per = {s: m.get(key) for s, m in meta["per_suite"].items()}
                raise UsageError(f"{index}: the suites disagree on {key} ({per}); train on one suite's episodes")
        for key in ("action_dim", "state_dim"):
            if meta.get(key) is not None and meta[key] != spec[key]:
                raise UsageError(f"{index}: metadata says {key} {meta[key]}, {files[0].name} has {spec[key]}")
        if meta.get("cameras") and sorted(meta["cameras"]) == have:
            spec["cameras"] = list(meta["cameras"])
        spec["layout"] = meta.get("layout")
    elif isinstance(doc, dict):      # an index without metadata: its per-suite camera lists give the order
        listed = doc.get("cameras") or {}
        orders = {tuple(v) for v in (listed.values() if isinstance(listed, dict) else [listed]) if v}
        if len(orders) == 1 and sorted(next(iter(orders))) == have:
            spec["cameras"] = list(next(iter(orders)))
        if isinstance(doc.get("layout"), str):
            spec["layout"] = doc["layout"]
    if not spec["cameras"]:
        raise UsageError(f"{files[0]}: no images_<camera> arrays (record with a suite that renders cameras)")
    return spec
