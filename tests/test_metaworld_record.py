"""`deva-bench record`: scripted-expert episodes as npz files, read back, replayed in a fresh env."""
import json

import numpy as np
import pytest

import deva_bench
from deva_bench.cli import main as cli_main
from deva_bench.datasets.npz import read_episode

pytest.importorskip("metaworld")
pytestmark = pytest.mark.sim


def test_record_writes_replayable_episodes(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = cli_main(["record", "metaworld_mt10", "--policy", "scripted", "--tasks", "0", "--rollouts", "2",
                   "--out", str(out), "--no-progress", "--no-report"])
    assert rc == 0
    index = json.loads((out / "dataset.json").read_text())
    assert index["format"] == "deva-bench-npz/2" and len(index["episodes"]) == 2
    runs = {json.loads(line)["episode"]: json.loads(line) for line in (out / "episodes.jsonl").open()}
    for entry in index["episodes"]:
        ep = read_episode(out / entry["file"])
        t = len(ep["actions"])
        assert t == entry["steps"] == runs[entry["key"]["episode"]]["steps"]
        assert ep["images_corner2"].shape == (t, 128, 128, 3) and ep["images_corner2"].dtype == np.uint8
        assert ep["actions"].shape == (t, 4) and ep["actions"].dtype == np.float32
        assert ep["state"].shape == (t, 4) and ep["instruction"] == "reach the goal position"
        assert ep["success"][-1] and not ep["success"][:-1].any()
        # Replay the recorded actions from the same seed and goal: same states, same success.
        env = deva_bench.make("metaworld_mt10", 0, cameras=())
        try:
            obs, _ = env.reset(seed=entry["key"]["seed"], options={"init_state": entry["key"]["episode"]})
            for i in range(t):
                assert np.allclose(obs["state"], ep["state"][i], atol=1e-6)
                obs, _, terminated, _, _ = env.step(ep["actions"][i])
            assert terminated
        finally:
            env.close()
    # The DeVA trainer's reader accepts the files as they are.
    deva_data = pytest.importorskip("deva_bench.models.deva.data")
    ep = deva_data.read_episode(out / index["episodes"][0]["file"], ("corner2",))
    assert ep["instruction"] == "reach the goal position"


def test_record_needs_out(capsys):
    assert cli_main(["record", "metaworld_mt10", "--policy", "scripted"]) == 2
    assert "--out" in capsys.readouterr().err
