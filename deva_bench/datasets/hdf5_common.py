"""Pieces the HDF5 demo readers share (robomimic-style files: ``data/demo_<i>/{actions, obs/...}``):
opening a file with a one-line error, the demos in numeric order, RGB or JPEG frames, LIBERO's
8-dim state and robosuite's quaternion -> axis-angle. Needs ``h5py`` (requirements/deva.txt)."""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from deva_bench.errors import UsageError


def h5py():
    try:
        import h5py as _h5py
    except ImportError:
        raise UsageError("reading HDF5 demos needs h5py: .venv/bin/pip install -r requirements/deva.txt") from None
    return _h5py


def hdf5_files(root: Path) -> list[Path]:
    """Every ``*.hdf5`` under ``root`` (recursively, sorted by relative path)."""
    root = Path(root)
    return sorted((p for p in root.rglob("*.hdf5") if p.is_file()), key=lambda p: str(p.relative_to(root)))


def open_file(path: Path):
    try:
        return h5py().File(path, "r")
    except OSError as e:
        raise UsageError(f"{path}: not a readable HDF5 file ({e})") from None


def demos(f, path: Path) -> list[str]:
    """The ``data/demo_<i>`` group names in numeric order; UsageError without a ``data`` group."""
    if "data" not in f:
        raise UsageError(f"{path}: no 'data' group (a demo file holds data/demo_<i>/...; top level has "
                         f"{sorted(f.keys())})")
    names = [k for k in f["data"].keys() if k.startswith("demo_") and k[5:].isdigit()]
    return sorted(names, key=lambda k: int(k[5:]))


def need(group, key: str, where: str):
    if key not in group:
        raise UsageError(f"{where}: no {key!r} (has {sorted(group.keys())})")
    return group[key]


def frames(obs, name: str, where: str) -> np.ndarray:
    """Camera ``name`` of an ``obs`` group: ``<name>`` (T, H, W, 3) uint8, or ``<name>_jpeg`` (T
    variable-length byte arrays, decoded with Pillow)."""
    if name in obs:
        arr = np.asarray(obs[name][()])
        if arr.dtype != np.uint8 or arr.ndim != 4 or arr.shape[-1] != 3:
            raise UsageError(f"{where}/{name}: expected uint8 (T, H, W, 3), found {arr.dtype} {arr.shape}")
        return arr
    if f"{name}_jpeg" in obs:
        from PIL import Image

        out = [np.asarray(Image.open(io.BytesIO(np.asarray(b, dtype=np.uint8).tobytes())).convert("RGB"))
               for b in obs[f"{name}_jpeg"]]
        return np.stack(out).astype(np.uint8) if out else np.zeros((0, 1, 1, 3), np.uint8)
    raise UsageError(f"{where}: no {name!r} or {name + '_jpeg'!r} camera (has {sorted(obs.keys())})")


def quat2axisangle(quat: np.ndarray) -> np.ndarray:
    """robosuite's ``quat2axisangle`` (x, y, z, w; w clipped to [-1, 1]; zeros at the identity), per row."""
    q = np.asarray(quat, dtype=np.float64).reshape(-1, 4)
    out = np.zeros((len(q), 3))
    for i, (x, y, z, w) in enumerate(q):
        w = min(max(w, -1.0), 1.0)
        den = math.sqrt(1.0 - w * w)
        if not math.isclose(den, 0.0):
            out[i] = np.array([x, y, z]) * 2.0 * math.acos(w) / den
    return out


def axisangle2quat(vec: np.ndarray) -> np.ndarray:
    """The inverse of :func:`quat2axisangle` (x, y, z, w with w >= 0), per row."""
    v = np.asarray(vec, dtype=np.float64).reshape(-1, 3)
    angle = np.linalg.norm(v, axis=1, keepdims=True)
    axis = np.divide(v, angle, out=np.zeros_like(v), where=angle > 1e-12)
    return np.concatenate([axis * np.sin(angle / 2), np.cos(angle / 2)], axis=1)


def libero_state(obs, robot_states, where: str) -> np.ndarray:
    """LIBERO's 8-dim state as the suite records it (``state_layout`` of suites/libero.yaml: eef
    position, axis-angle, gripper qpos): from ``obs/ee_pos`` + ``ee_ori`` + ``gripper_states`` when
    present, else from ``robot_states`` (gripper qpos 2, eef pos 3, eef quat 4)."""
    if all(k in obs for k in ("ee_pos", "ee_ori", "gripper_states")):
        return np.concatenate([np.asarray(obs[k][()], dtype=np.float64) for k in ("ee_pos", "ee_ori", "gripper_states")],
                              axis=1).astype(np.float32)
    if robot_states is None or np.ndim(robot_states) != 2 or np.shape(robot_states)[1] < 9:
        raise UsageError(f"{where}: no state (neither obs/ee_pos+ee_ori+gripper_states nor a 9-wide robot_states)")
    rs = np.asarray(robot_states, dtype=np.float64)
    return np.concatenate([rs[:, 2:5], quat2axisangle(rs[:, 5:9]), rs[:, 0:2]], axis=1).astype(np.float32)


def instruction_from_filename(path: Path) -> str:
    """A LIBERO task from its file name as Cosmos-Policy reads it: ``<words>_demo.hdf5``, the words
    after the last one naming the scene (``..._SCENE3_``), joined by spaces."""
    stem = path.name[:-len("_demo.hdf5")] if path.name.endswith("_demo.hdf5") else path.stem
    words = stem.split("_")
    scene = [i for i, w in enumerate(words) if "SCENE" in w]
    return " ".join(words[scene[-1] + 1:] if scene else words)


def problem_info(f) -> dict | None:
    """LIBERO's ``data.attrs["problem_info"]`` (JSON), or None."""
    raw = f["data"].attrs.get("problem_info") if "data" in f else None
    if raw is None:
        return None
    try:
        return json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
    except ValueError:
        return None
