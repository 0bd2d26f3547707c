"""Dataset writing lives in deva_bench/datasets (one npz writer); training orchestration in models/deva."""
from pathlib import Path

import numpy as np

import deva_bench
from deva_bench.datasets.npz import read_episode, write_episode
from deva_bench.datasets.recorder import DatasetRecorder
from deva_bench.types import EpisodeKey, EpisodeResult

PKG = Path(deva_bench.__file__).parent


def _sources():
    return {p.relative_to(PKG).as_posix(): p.read_text() for p in PKG.rglob("*.py")}


def test_one_npz_writer_and_no_training_loop_in_commands():
    src = _sources()
    assert [f for f, t in src.items() if "savez" in t] == ["datasets/npz.py"]
    for f, t in src.items():
        if f.startswith(("commands/", "record/", "cli.py")):
            for needle in ("savez", ".backward(", "optim.", "save_checkpoint", "EpisodeDataset(", "EpisodeBuffer("):
                assert needle not in t, f"{f} still does {needle!r}"


def test_write_episode_round_trip_is_atomic(tmp_path):
    imgs = {"agentview": np.zeros((3, 4, 4, 3), np.uint8)}
    p = write_episode(tmp_path / "d" / "ep.npz", imgs, np.ones((3, 7)), np.zeros((3, 8)), "pick",
                      depth={"agentview": np.ones((3, 4, 4))})
    assert sorted(x.name for x in p.parent.iterdir()) == ["ep.npz"]  # no temp file left
    ep = read_episode(p)
    assert ep["instruction"] == "pick" and ep["actions"].dtype == np.float32
    assert ep["depth_agentview"].shape == (3, 4, 4) and ep["images_agentview"].dtype == np.uint8


def test_recorder_keeps_successes_and_indexes_them(tmp_path):
    class Proto:
        def __init__(self, name):
            self.name, self.cameras, self.resolution = name, ("agentview",), (4, 4)
            self.options = {"state_layout": ["x"]}

    rec = DatasetRecorder(tmp_path, keep="success")
    for i, ok in enumerate([True, False]):
        key = EpisodeKey("s", 0, 0, i)
        obs = {"images": {"agentview": np.full((4, 4, 3), i, np.uint8)}, "state": np.zeros(1), "instruction": "go"}
        rec.start_episode(key, {}, obs)
        rec.log_step(0, obs, np.zeros(2), 0.0, {"success": ok})
        rec.end_episode(EpisodeResult(key, ok, 1, 0.1))
    assert [e["file"] for e in rec.entries] == ["s_t0_s0_e0.npz"]
    import json

    index = json.loads(rec.write_index(tmp_path, [Proto("s")], {"name": "p"}).read_text())
    assert index["format"] == "deva-bench-npz/1" and index["cameras"] == {"s": ["agentview"]}
    assert read_episode(tmp_path / "s_t0_s0_e0.npz")["actions"].shape == (1, 2)
