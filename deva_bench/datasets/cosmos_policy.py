"""The LIBERO / RoboCasa training data published with Cosmos-Policy (``nvidia/LIBERO-Cosmos-Policy``,
``nvidia/RoboCasa-Cosmos-Policy``): the replayed, no-op-filtered demos DeVA trains on.

Layout (as Cosmos-Policy's ``cosmos_policy/datasets/{libero,robocasa}_dataset.py`` read it):
one folder per suite (e.g. ``libero_spatial_no_noops_rerendered/``) of ``<TASK>_demo.hdf5``
files, each with ``data/demo_<i>``:

- LIBERO: ``obs/agentview_rgb`` + ``obs/eye_in_hand_rgb`` (T, H, W, 3) uint8, or the same with a
  ``_jpeg`` suffix (one JPEG byte array per frame); stored upright (robosuite's render flipped
  vertically); ``actions`` (T, 7); ``robot_states`` (T, 9: gripper qpos 2, eef pos 3, eef quat 4)
  and ``obs/ee_pos`` / ``ee_ori`` / ``gripper_states``; the instruction is the file name's task
  words (no ``problem_info`` attribute: that is how it differs from LIBERO's originals,
  :mod:`deva_bench.datasets.libero_hdf5`).
- RoboCasa: ``obs/robot0_agentview_left_rgb``, ``robot0_agentview_right_rgb``,
  ``robot0_eye_in_hand_rgb`` (or ``_jpeg``), upright; ``actions`` (T, 12; the first 7 -- arm and
  gripper -- are what Cosmos-Policy and DeVA train on), ``robot_states`` (T, 9); the instruction in
  the demo's ``task_description`` attribute.

The T5 embedding files shipped beside them (``*_t5_embeddings.pkl``) are pickles and are never
read: the instruction text is kept and encoded by the model's own text encoder.

Each demo becomes the episode record ``train`` reads: LIBERO frames turned to the LIBERO suite's
orientation (``openpi``: upright mirrored left-right) and its 8-dim state (eef pos, axis-angle,
gripper); RoboCasa frames as stored (the suite's ``flip_vertical`` is upright), state (eef pos,
quat, gripper qpos: Cosmos-Policy's world-frame eef pose where the suite records the base frame),
7-dim actions. :func:`write_libero` / :func:`write_robocasa` make files of this layout from such
records (the tests build theirs from ``deva-bench record`` output).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from deva_bench.datasets import hdf5_common as H

NAME = "cosmos_policy"
LIBERO = {"agentview": "agentview_rgb", "robot0_eye_in_hand": "eye_in_hand_rgb"}
ROBOCASA = {c: f"{c}_rgb" for c in ("robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand")}
ROBOCASA_ACTION_DIM = 7


def _mirror(frames: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(frames[:, :, ::-1])        # upright <-> openpi (an involution)


def _has(obs, key: str) -> bool:
    return key in obs or f"{key}_jpeg" in obs


def kind(obs) -> str | None:
    """``"robocasa"``, ``"libero"`` or None: which published layout a demo's ``obs`` group has."""
    if all(_has(obs, k) for k in ROBOCASA.values()):
        return "robocasa"
    if all(_has(obs, k) for k in LIBERO.values()):
        return "libero"
    return None


def read_file(path: Path, suite: str) -> Iterator[tuple[str, dict]]:
    """(name, episode record) for every demo of one file."""
    with H.open_file(path) as f:
        for demo in H.demos(f, path):
            where = f"{path}:data/{demo}"
            g = f["data"][demo]
            obs = H.need(g, "obs", where)
            which = kind(obs)
            actions = np.asarray(H.need(g, "actions", where)[()], dtype=np.float32)
            robot = np.asarray(H.need(g, "robot_states", where)[()], dtype=np.float64) if which == "robocasa" else (
                g["robot_states"][()] if "robot_states" in g else None)
            if which == "robocasa":
                rec = {f"images_{c}": H.frames(obs, k, f"{where}/obs") for c, k in ROBOCASA.items()}
                rec.update(actions=actions[:, :ROBOCASA_ACTION_DIM],
                           state=np.concatenate([robot[:, 2:5], robot[:, 5:9], robot[:, 0:2]], 1).astype(np.float32),
                           instruction=str(g.attrs.get("task_description", "")) or H.instruction_from_filename(path))
            elif which == "libero":
                rec = {f"images_{c}": _mirror(H.frames(obs, k, f"{where}/obs")) for c, k in LIBERO.items()}
                rec.update(actions=actions, state=H.libero_state(obs, robot, where),
                           instruction=str(g.attrs.get("task_description", "")) or H.instruction_from_filename(path))
            else:
                from deva_bench.errors import UsageError

                raise UsageError(f"{where}/obs: neither Cosmos-Policy layout: LIBERO wants {sorted(LIBERO.values())}, "
                                 f"RoboCasa {sorted(ROBOCASA.values())} (each raw or _jpeg); found {sorted(obs.keys())}")
            yield f"{suite}_{path.stem}_{demo}", rec


def _images(obs, key: str, frames: np.ndarray, jpeg: bool) -> None:
    if not jpeg:
        obs.create_dataset(key, data=frames)
        return
    import io

    from PIL import Image

    h5 = H.h5py()
    blobs = []
    for frame in frames:
        buf = io.BytesIO()
        Image.fromarray(frame).save(buf, format="JPEG", quality=95)
        blobs.append(np.frombuffer(buf.getvalue(), dtype=np.uint8))
    ds = obs.create_dataset(f"{key}_jpeg", (len(blobs),), dtype=h5.vlen_dtype(np.uint8))
    for i, b in enumerate(blobs):
        ds[i] = b


def _write(path: Path, episodes: list[dict], cams: dict, to_file, state_cols, jpeg: bool, language: str | None):
    h5 = H.h5py()
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5.File(path, "w") as f:
        data = f.create_group("data")
        for i, ep in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            obs = g.create_group("obs")
            for cam, key in cams.items():
                _images(obs, key, to_file(np.asarray(ep[f"images_{cam}"], dtype=np.uint8)), jpeg)
            s = np.asarray(ep["state"], dtype=np.float64)
            robot, extra = state_cols(s)
            for k, v in extra.items():
                obs.create_dataset(k, data=v)
            g.create_dataset("robot_states", data=robot)
            g.create_dataset("actions", data=np.asarray(ep["actions"], dtype=np.float64))
            g.create_dataset("rewards", data=np.r_[np.zeros(len(s) - 1), 1].astype(np.uint8))
            g.create_dataset("dones", data=np.r_[np.zeros(len(s) - 1), 1].astype(np.uint8))
            if language is not None:
                g.attrs["task_description"] = language
    return path


def write_libero(path: Path, episodes: list[dict], jpeg: bool = False) -> Path:
    """A Cosmos-Policy LIBERO file (``<TASK>_demo.hdf5``; the task is its name) from episode records."""
    def cols(s):
        return (np.concatenate([s[:, 6:8], s[:, :3], H.axisangle2quat(s[:, 3:6])], 1),
                {"ee_pos": s[:, :3], "ee_ori": s[:, 3:6], "ee_states": s[:, :6], "gripper_states": s[:, 6:8]})
    return _write(path, episodes, LIBERO, _mirror, cols, jpeg, None)


def write_robocasa(path: Path, episodes: list[dict], language: str, jpeg: bool = False) -> Path:
    """A Cosmos-Policy RoboCasa file from episode records (state: eef pos 3, quat 4, gripper 2)."""
    def cols(s):
        return np.concatenate([s[:, 7:9], s[:, :3], s[:, 3:7]], 1), {"ee_pos": s[:, :3], "gripper_states": s[:, 7:9]}
    return _write(path, episodes, ROBOCASA, lambda x: x, cols, jpeg, language)
