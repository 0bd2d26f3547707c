"""LIBERO's original demonstration files (``<suite>/<TASK>_demo.hdf5``, robomimic layout).

Read: ``data.attrs["problem_info"]`` (JSON; its ``language_instruction``), and per
``data/demo_<i>``: ``actions`` (T, 7), ``obs/agentview_rgb`` and ``obs/eye_in_hand_rgb`` (T, H, W,
3) uint8 as robosuite renders them (bottom-up), ``obs/ee_pos`` (T, 3), ``obs/ee_ori`` (T, 3,
axis-angle), ``obs/gripper_states`` (T, 2) (or ``robot_states``: gripper 2, eef pos 3, quat 4).
Everything else (``states``, ``rewards``, ``dones``, ``joint_states``, ``env_args``) is ignored.

Each demo becomes the episode record ``train`` reads (:mod:`deva_bench.datasets.npz`): cameras
``agentview`` / ``robot0_eye_in_hand`` turned to the LIBERO suite's image orientation (``openpi``:
raw[::-1, ::-1]), the 8-dim state of ``suites/libero.yaml``. :func:`write` makes a file of this
layout from such records (the tests build theirs from ``deva-bench record`` output).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from deva_bench.datasets import hdf5_common as H

NAME = "libero_hdf5"
CAMERAS = {"agentview": "agentview_rgb", "robot0_eye_in_hand": "eye_in_hand_rgb"}


def _to_suite(raw: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(raw[:, ::-1, ::-1])      # openpi orientation, an involution


def matches(f) -> bool:
    """A LIBERO original: its ``data`` group carries ``problem_info``."""
    return H.problem_info(f) is not None


def read_file(path: Path, suite: str) -> Iterator[tuple[str, dict]]:
    """(name, episode record) for every demo of one file."""
    with H.open_file(path) as f:
        info = H.problem_info(f) or {}
        instruction = info.get("language_instruction") or H.instruction_from_filename(path)
        for demo in H.demos(f, path):
            where = f"{path}:data/{demo}"
            g = f["data"][demo]
            obs = H.need(g, "obs", where)
            actions = np.asarray(H.need(g, "actions", where)[()], dtype=np.float32)
            rec = {f"images_{cam}": _to_suite(H.frames(obs, key, f"{where}/obs")) for cam, key in CAMERAS.items()}
            rec.update(actions=actions, instruction=str(instruction),
                       state=H.libero_state(obs, g["robot_states"][()] if "robot_states" in g else None, where))
            yield f"{suite}_{path.stem}_{demo}", rec


def write(path: Path, episodes: list[dict], language: str, problem_name: str = "libero_tabletop_manipulation") -> Path:
    """One ``<TASK>_demo.hdf5`` of LIBERO's layout from episode records (suite orientation, 8-dim state)."""
    h5 = H.h5py()
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"problem_name": problem_name, "domain_name": "robosuite",
                                                 "language_instruction": language})
        data.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero_Tabletop_Manipulation"})
        for i, ep in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            obs = g.create_group("obs")
            for cam, key in CAMERAS.items():
                obs.create_dataset(key, data=_to_suite(ep[f"images_{cam}"]))      # back to robosuite's raw render
            s = np.asarray(ep["state"], dtype=np.float64)
            obs.create_dataset("ee_pos", data=s[:, :3])
            obs.create_dataset("ee_ori", data=s[:, 3:6])
            obs.create_dataset("ee_states", data=s[:, :6])
            obs.create_dataset("gripper_states", data=s[:, 6:8])
            obs.create_dataset("joint_states", data=np.zeros((len(s), 7)))
            g.create_dataset("actions", data=np.asarray(ep["actions"], dtype=np.float64))
            g.create_dataset("robot_states", data=np.concatenate([s[:, 6:8], s[:, :3], H.axisangle2quat(s[:, 3:6])], 1))
            g.create_dataset("rewards", data=np.zeros(len(s), np.uint8))
            g.create_dataset("dones", data=np.zeros(len(s), np.uint8))
            g.attrs["num_samples"] = len(s)
    return path
