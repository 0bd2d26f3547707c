"""Episodes as one ``.npz`` file each (numpy only; loaded with ``allow_pickle=False``).

Keys of an episode file (T steps; see docs/deva.md):

- ``images_<camera>``  uint8 (T, H, W, 3), one per camera (names as the suite's cameras)
- ``actions``          float32 (T, A)
- ``state``            float32 (T, S)
- ``instruction``      str (a 0-d unicode array)
- optional ``affordance_<camera>`` float (T, H, W) in [0, 1] (contact heatmaps)
- optional ``depth_<camera>``      float (T, H, W) relative depth in [0, 1] (0 near, 1 far, NaN = invalid;
  format ``deva-bench-npz/2``: metric depth of older datasets is a one-line error)

This is the layout :mod:`deva_bench.datasets.npz` writes (``deva-bench record``, or
``write_episode`` from arrays); its extra keys (reward, success, sim_obs) are ignored here, as are
``dataset.json`` and ``*.tmp.npz`` files.

:class:`EpisodeDataset` tiles the cameras into the config's frame (the guidance targets through
:func:`deva_bench.models.deva.targets.tiled_targets`, validity from NaN) and cuts training samples:
the frame at t plus ``future_frames`` frames every ``stride`` steps (a per-frame tokenizer), or
with ``contiguous`` the whole clip t .. t + future_frames * stride (a tokenizer that compresses
time ``stride`` x: 1 + F * stride frames -> 1 + F latent frames; the paper's 25 / 33-frame clips)
whose guidance targets stay at the latent stride (1 + F frames: t, t + stride, ...), the action chunk
a[t : t + chunk] (padded with the last action; with ``delta_dims`` those dims relative to the
state at t, the paper's YAM mask) and the state at t. Normalisation: ``norm`` ``minmax``
(symmetric translation dims 0-2 for actions) or ``percentile`` (1st / 99th, actions and states).
:func:`dataset_spec` reads what a directory holds (cameras, layout, dims) for a fresh config.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deva_bench.datasets import npz
from deva_bench.errors import UsageError
from deva_bench.models.deva.normalize import Normalizer
from deva_bench.models.deva.targets import tiled_targets
from deva_bench.models.deva.tiling import LAYOUTS, tile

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
    for c in cameras:
        _check_relative_depth(path, f"depth_{c}", data.get(f"depth_{c}"))
    return data


def _check_relative_depth(path: Path, key: str, depth: np.ndarray | None) -> None:
    """UsageError unless ``depth`` (if any) is relative depth: finite values in [0, 1], NaN invalid."""
    if depth is None or depth.size == 0:
        return
    d = np.asarray(depth, dtype=np.float32)
    finite = d[np.isfinite(d)]
    if np.isinf(d).any() or (finite.size and (finite.min() < 0.0 or finite.max() > 1.0 + 1e-3)):
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (np.nan, np.nan)
        raise UsageError(f"{path}: {key!r} is not relative depth in [0, 1] (NaN = invalid; it holds "
                         f"{lo:.3g}..{hi:.3g}{', inf' if np.isinf(d).any() else ''}): format {npz.FORMAT} "
                         "wants near 0, far 1; re-record the dataset with deva-bench record")


@dataclass
class Sample:
    frames: np.ndarray          # (1+F, H, W, 3) uint8; contiguous: (1+F*stride, H, W, 3)
    actions: np.ndarray         # (chunk, A) normalised
    state: np.ndarray           # (S,) normalised
    instruction: str
    affordance: np.ndarray | None   # (1+F, h, w) in [0, 1] (latent stride)
    depth: np.ndarray | None        # (1+F, h, w) relative depth in [0, 1] (0 where invalid)
    depth_valid: np.ndarray | None  # (1+F, h, w) 1 where the target depth is defined (from NaN)


class EpisodeDataset:
    """All episodes of a directory (``*.npz``), tiled and indexed by (episode, t). Frames are
    tiled to ``size``; the guidance targets to ``target_size`` (default ``size``: what the
    decoders output) by :func:`~deva_bench.models.deva.targets.tiled_targets`."""

    def __init__(self, directory: Path, cameras: tuple[str, ...], layout: str, size: tuple[int, int],
                 future_frames: int, stride: int, chunk: int, norm: str = "minmax",
                 delta_dims: list[int] | tuple[int, ...] = (), target_size: tuple[int, int] | None = None,
                 contiguous: bool = False):
        files = sorted(f for f in Path(directory).glob("*.npz") if not f.name.endswith(".tmp.npz"))
        if not files:
            raise UsageError(f"no episodes (*.npz) in {directory}; see docs/deva.md for the format")
        self.future, self.stride, self.chunk, self.delta_dims = future_frames, stride, chunk, list(delta_dims)
        self.contiguous = contiguous
        self.episodes = []
        for f in files:
            ep = read_episode(f, cameras)
            if len(ep["actions"]) == 0:
                continue
            tiled = {"frames": np.stack([tile([ep[f"images_{c}"][i] for c in cameras], layout, size)
                                         for i in range(len(ep["actions"]))]),
                     **tiled_targets(ep, cameras, layout, size, target_size or size)}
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
        return {"action_norm": self.action_norm.to_dict(), "state_norm": self.state_norm.to_dict()}

    def sample(self, i: int) -> Sample:
        e, t = self.index[i]
        ep = self.episodes[e]
        n = len(ep["actions"])
        times = [min(t + k * self.stride, n - 1) for k in range(self.future + 1)]      # latent stride
        clip = [min(t + k, n - 1) for k in range(self.future * self.stride + 1)] if self.contiguous else times
        acts = ep["actions"][[min(t + k, n - 1) for k in range(self.chunk)]].astype(np.float64)
        if self.delta_dims:
            acts[:, self.delta_dims] -= ep["state"][t][self.delta_dims]
        aff = ep["affordance"][times] if self.has_affordance else None
        depth = ep["depth"][times] if self.has_depth else None
        valid = ep["depth_valid"][times] if self.has_depth else None
        return Sample(frames=ep["frames"][clip], actions=self.action_norm.normalize(acts),
                      state=self.state_norm.normalize(ep["state"][t]), instruction=ep["instruction"],
                      affordance=aff, depth=depth, depth_valid=valid)


def dataset_spec(directory: Path) -> dict:
    """What the episodes in ``directory`` hold: ``cameras``, ``action_dim``, ``state_dim`` and
    ``layout`` (or None). From the dataset's metadata
    (:func:`deva_bench.datasets.metadata.read_metadata`) when ``deva-bench record`` wrote one,
    checked against the arrays (suites that disagree on a field, dims that differ, or a layout
    that does not tile the cameras are a one-line error); else from the arrays (cameras: the sorted
    ``images_*`` keys)."""
    from deva_bench.datasets.metadata import read_metadata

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
    if not have:
        raise UsageError(f"{files[0]}: no images_<camera> arrays (record with a suite that renders cameras)")
    spec = {"cameras": have, "action_dim": int(dims["actions"]), "state_dim": int(dims["state"]), "layout": None}
    meta = read_metadata(directory)
    if meta is None:
        return spec
    index = directory / "dataset.json"
    for key in ("cameras", "layout", "action_dim", "state_dim"):
        if key in meta and meta[key] is None and meta.get("per_suite"):
            per = {s: m.get(key) for s, m in meta["per_suite"].items()}
            raise UsageError(f"{index}: the suites disagree on {key} ({per}); train on one suite's episodes")
    for key in ("action_dim", "state_dim"):
        if meta.get(key) is not None and meta[key] != spec[key]:
            raise UsageError(f"{index}: metadata says {key} {meta[key]}, {files[0].name} has {spec[key]}")
    if meta.get("cameras"):
        if not set(meta["cameras"]) <= set(have):
            raise UsageError(f"{index}: metadata says cameras {list(meta['cameras'])}, {files[0].name} has "
                             f"images of {have}")
        spec["cameras"] = list(meta["cameras"])
    layout = meta.get("layout")
    if layout is not None:
        if layout not in LAYOUTS or LAYOUTS[layout][2] != len(spec["cameras"]):
            views = LAYOUTS[layout][2] if layout in LAYOUTS else "an unknown number of"
            raise UsageError(f"{index}: metadata layout {layout!r} tiles {views} view(s), the dataset has "
                             f"{len(spec['cameras'])} camera(s) {spec['cameras']}")
        spec["layout"] = layout
    return spec
