"""One reader interface for the training data layouts ``deva-bench train`` accepts.

Formats (``--data-format``; ``auto`` detects): ``npz`` (the project's episodes,
:mod:`deva_bench.datasets.npz`), ``cosmos_policy`` (the LIBERO / RoboCasa data published with
Cosmos-Policy, :mod:`deva_bench.datasets.cosmos_policy`), ``libero_hdf5`` (LIBERO's original
demos, :mod:`deva_bench.datasets.libero_hdf5`). :func:`read_episodes` yields the same episode
records for each (the dict :func:`deva_bench.datasets.npz.read_episode` returns); :func:`prepare`
gives ``train`` a directory of npz episodes: the data itself, or -- for the HDF5 layouts -- a
conversion written once into a cache directory (with ``dataset.json`` metadata: cameras, layout,
dims per suite folder) and reused while the source files are unchanged.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Iterator

import numpy as np

from deva_bench.errors import UsageError

FORMATS = ("npz", "cosmos_policy", "libero_hdf5")
CONVERTER = "deva-bench-readers/1"
STATE_LAYOUT = {
    "libero": ["eef_pos_x", "eef_pos_y", "eef_pos_z", "axis_angle_x", "axis_angle_y", "axis_angle_z",
               "gripper_qpos_0", "gripper_qpos_1"],
    "robocasa": ["eef_x", "eef_y", "eef_z", "eef_qx", "eef_qy", "eef_qz", "eef_qw", "gripper_qpos_0",
                 "gripper_qpos_1"],
}


def _npz_files(path: Path) -> list[Path]:
    return [f for f in path.glob("*.npz") if not f.name.endswith(".tmp.npz")]


def file_format(path: Path) -> str | None:
    """``libero_hdf5`` / ``cosmos_policy`` / None: the layout of one HDF5 file (its first demo)."""
    from deva_bench.datasets import cosmos_policy, hdf5_common, libero_hdf5

    with hdf5_common.open_file(path) as f:
        if "data" not in f:
            return None
        if libero_hdf5.matches(f):
            return libero_hdf5.NAME
        names = hdf5_common.demos(f, path)
        if names and "obs" in f["data"][names[0]] and cosmos_policy.kind(f["data"][names[0]]["obs"]):
            return cosmos_policy.NAME
    return None


def detect(path: Path) -> str:
    """The format of the directory ``path``; UsageError naming what was found when it is none of them."""
    from deva_bench.datasets.hdf5_common import hdf5_files

    path = Path(path)
    if not path.is_dir():
        raise UsageError(f"--data {path}: not a directory")
    if _npz_files(path):
        return "npz"
    files = hdf5_files(path)
    if not files:
        raise UsageError(f"--data {path}: no episodes (*.npz) and no demo files (*.hdf5); formats: {', '.join(FORMATS)}")
    fmt = file_format(files[0])
    if fmt is None:
        raise UsageError(f"{files[0]}: an unknown HDF5 layout (neither LIBERO's demos with data.attrs['problem_info'] "
                         "nor Cosmos-Policy's LIBERO / RoboCasa cameras); see docs/deva.md 'Reading published datasets'")
    return fmt


def _suite(root: Path, file: Path) -> str:
    rel = file.relative_to(root).parts
    return rel[0] if len(rel) > 1 else root.name


def read_episodes(path: Path, fmt: str) -> Iterator[tuple[str, str, dict]]:
    """(name, suite folder, episode record) for every episode of ``path`` in format ``fmt``."""
    path = Path(path)
    if fmt not in FORMATS:
        raise UsageError(f"--data-format {fmt!r}: unknown; valid: auto, {', '.join(FORMATS)}")
    if fmt == "npz":
        from deva_bench.datasets.npz import read_episode

        for f in sorted(_npz_files(path)):
            yield f.stem, path.name, read_episode(f)
        return
    from deva_bench.datasets import cosmos_policy, libero_hdf5
    from deva_bench.datasets.hdf5_common import hdf5_files

    reader = {"cosmos_policy": cosmos_policy.read_file, "libero_hdf5": libero_hdf5.read_file}[fmt]
    files = hdf5_files(path)
    if not files:
        raise UsageError(f"--data {path}: no *.hdf5 demo files for --data-format {fmt}")
    for file in files:
        found = file_format(file)
        if found != fmt:
            raise UsageError(f"{file}: {'an unknown layout' if found is None else 'a ' + found + ' file'}, "
                             f"not {fmt} (one format per --data directory)")
        suite = _suite(path, file)
        for name, rec in reader(file, suite):
            yield name, suite, rec


def _source(path: Path, fmt: str) -> dict:
    from deva_bench.datasets.hdf5_common import hdf5_files

    files = [[str(f.relative_to(path)), f.stat().st_size, f.stat().st_mtime_ns] for f in hdf5_files(path)]
    return {"path": str(Path(path).resolve()), "format": fmt, "converter": CONVERTER, "files": files}


def _check(name: str, rec: dict) -> int:
    t = len(rec["actions"])
    for k, v in rec.items():
        if k != "instruction" and len(v) != t:
            raise UsageError(f"{name}: {k!r} has {len(v)} steps, actions has {t}")
    return t


def convert(path: Path, fmt: str, dest: Path) -> Path:
    """Write every episode of ``path`` as npz into ``dest`` (+ ``dataset.json`` with metadata, written
    last); a ``dest`` already converted from the same unchanged files is reused as it is."""
    from deva_bench.datasets.metadata import combine
    from deva_bench.datasets.npz import save_arrays, write_index

    path, dest = Path(path), Path(dest)
    source = _source(path, fmt)
    index = dest / "dataset.json"
    if index.is_file():
        try:
            old = json.loads(index.read_text()).get("source")
        except (OSError, ValueError):
            old = None
        if old == source:
            return dest
        if old is None or old.get("path") != source["path"]:
            raise UsageError(f"--data-cache {dest}: holds other episodes ({'not a conversion' if old is None else old['path']});"
                             " choose another --data-cache")
    elif _npz_files(dest) and not (dest / ".converting").is_file():
        raise UsageError(f"--data-cache {dest}: holds npz files that are not a conversion; choose another --data-cache")
    dest.mkdir(parents=True, exist_ok=True)
    (dest / ".converting").write_text(json.dumps(source))
    for f in _npz_files(dest):
        f.unlink()
    index.unlink(missing_ok=True)
    per_suite: dict[str, dict] = {}
    entries = []
    for name, suite, rec in read_episodes(path, fmt):
        t = _check(name, rec)
        if t == 0:
            continue
        cams = [k[len("images_"):] for k in rec if k.startswith("images_")]
        fields = {"action_dim": int(rec["actions"].shape[1]), "state_dim": int(rec["state"].shape[1]),
                  "cameras": cams, "layout": "robocasa" if len(cams) == 3 else "libero",
                  "resolution": [int(x) for x in rec[f"images_{cams[0]}"].shape[1:3]],
                  "state_layout": STATE_LAYOUT["robocasa" if len(cams) == 3 else "libero"]}
        if suite in per_suite and per_suite[suite] != fields:
            raise UsageError(f"{name}: {fields} differs from the other episodes of {suite} ({per_suite[suite]})")
        per_suite[suite] = fields
        fname = re.sub(r"[^A-Za-z0-9_.-]+", "_", name) + ".npz"
        save_arrays(dest / fname, {**{k: v for k, v in rec.items() if k != "instruction"},
                                   "instruction": np.array(str(rec["instruction"]))})
        entries.append({"file": fname, "suite": suite, "steps": t, "instruction": str(rec["instruction"])})
    if not entries:
        raise UsageError(f"--data {path}: no non-empty demos")
    write_index(dest, {"metadata": combine(per_suite, None), "source": source}, entries)
    (dest / ".converting").unlink(missing_ok=True)
    return dest


def prepare(data: Path, fmt: str = "auto", cache: Path | None = None) -> tuple[Path, str]:
    """(directory of npz episodes for ``train``, the format read): ``data`` itself for npz, else
    its conversion in ``cache`` (required then)."""
    data = Path(data)
    if fmt not in ("auto", *FORMATS):
        raise UsageError(f"--data-format {fmt!r}: unknown; valid: auto, {', '.join(FORMATS)}")
    found = detect(data)
    if fmt != "auto" and found != fmt:
        raise UsageError(f"--data {data}: holds {found} data, not --data-format {fmt}")
    if found == "npz":
        return data, found
    if cache is None:
        raise UsageError(f"--data {data} is {found} data: it is converted once; say where with --data-cache DIR")
    return convert(data, found, Path(cache)), found
