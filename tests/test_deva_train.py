"""DeVA data format, normalisation, checkpoints and `deva-bench train deva` on a synthetic npz dataset."""
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from deva_bench.cli import main as cli  # noqa: E402
from deva_bench.errors import UsageError  # noqa: E402
from deva_bench.datasets.npz import write_episode  # noqa: E402
from deva_bench.models.deva.data import EpisodeDataset, read_episode  # noqa: E402
from deva_bench.models.deva.normalize import Normalizer  # noqa: E402
from deva_bench.models.deva.tiling import tile, untile  # noqa: E402

CAMS = ("agentview", "robot0_eye_in_hand")


def write_dataset(d, episodes=2, steps=10, size=64, depth=True):
    rng = np.random.default_rng(0)
    for e in range(episodes):
        imgs = {c: rng.integers(0, 256, (steps, size, size, 3), dtype=np.uint8) for c in CAMS}
        aff = {c: (rng.random((steps, size, size)) > 0.95).astype(np.float32) for c in CAMS}
        dep = {c: rng.uniform(0.5, 2.0, (steps, size, size)).astype(np.float32) for c in CAMS} if depth else None
        if depth:
            dep["agentview"][:, :4] = 0.0          # invalid depth rows
        acts = rng.uniform(-0.5, 1.0, (steps, 7))
        write_episode(d / f"ep{e:03d}.npz", imgs, acts, rng.normal(size=(steps, 8)), "put the bowl on the plate",
                      aff, dep)
    return d


def test_npz_format_read_back_and_dataset_samples(tmp_path):
    d = write_dataset(tmp_path / "data")
    ep = read_episode(d / "ep000.npz", CAMS)
    assert ep["images_agentview"].dtype == np.uint8 and ep["images_agentview"].shape == (10, 64, 64, 3)
    assert ep["actions"].dtype == np.float32 and ep["instruction"] == "put the bowl on the plate"
    ds = EpisodeDataset(d, CAMS, "libero", (32, 64), future_frames=2, stride=4, chunk=8)
    assert len(ds) == 20 and ds.has_affordance and ds.has_depth
    s = ds.sample(9)   # last step of episode 0: futures and chunk clamp to the end
    assert s.frames.shape == (3, 32, 64, 3) and s.actions.shape == (8, 7) and s.state.shape == (8,)
    assert s.affordance.shape == (3, 32, 64) and s.depth.shape == (3, 32, 64)
    assert np.all(s.depth_valid[:, :2, :32] == 0) and np.all(s.depth_valid[:, 2:] == 1)   # 4 rows of 64 -> 2 of 32
    assert np.all(np.abs(s.actions) <= 1.0)
    # the two views sit side by side, resized by block mean
    raw = read_episode(d / "ep001.npz", CAMS)
    first = ds.sample(10).frames[0]
    want = raw["images_robot0_eye_in_hand"][0].reshape(32, 2, 32, 2, 3).mean((1, 3)).round().astype(np.uint8)
    assert np.array_equal(first[:, 32:], want)


def test_bad_episode_names_the_missing_key(tmp_path):
    np.savez(tmp_path / "bad.npz", actions=np.zeros((3, 7), np.float32), state=np.zeros((3, 8), np.float32),
             instruction=np.array("x"), images_agentview=np.zeros((3, 8, 8, 3), np.uint8))
    with pytest.raises(UsageError, match="images_robot0_eye_in_hand"):
        read_episode(tmp_path / "bad.npz", CAMS)
    with pytest.raises(UsageError, match="no episodes"):
        EpisodeDataset(tmp_path / "empty", CAMS, "libero", (32, 64), 2, 4, 8)


def test_normalizer_symmetric_translation_and_percentile():
    x = np.array([[-0.2, 0.5, 0.1, 0.0, -1.0], [0.8, 1.0, 0.3, 2.0, 1.0]])
    n = Normalizer.fit(x)
    assert n.low[0] == -0.8 and n.high[0] == 0.8 and n.low[3] == 0.0 and n.high[3] == 2.0
    assert np.allclose(n.normalize(np.zeros((1, 5)))[0, :3], 0.0)      # zero motion stays zero
    assert np.allclose(n.unnormalize(n.normalize(x)), x, atol=1e-6)
    p = Normalizer.fit(np.linspace(0, 100, 1001)[:, None], mode="percentile")
    assert p.low[0] == pytest.approx(1.0) and p.high[0] == pytest.approx(99.0)
    assert Normalizer.from_dict(json.loads(json.dumps(n.to_dict()))) == n
    with pytest.raises(UsageError, match="minmax, percentile"):
        Normalizer.fit(x, mode="zscore")


def test_tiling_layouts_round_trip():
    views = [np.full((4, 4), i + 1.0) for i in range(3)]
    grid = tile(views, "robocasa", (8, 8))
    assert grid[4:, 4:].sum() == 0 and [v[0, 0] for v in untile(grid, "robocasa")] == [1, 2, 3]
    assert tile(views, "yam", (4, 12)).shape == (4, 12)
    with pytest.raises(UsageError, match="libero, robocasa, yam"):
        tile(views, "grid9", (8, 8))


def test_train_cli_two_stages_then_checkpoint_round_trip_is_bit_identical(tmp_path, capsys):
    from deva_bench.models.deva.checkpoint import load_checkpoint
    from deva_bench.policy.base import EpisodeInfo
    from deva_bench.policy.deva import DevaPolicy

    d = write_dataset(tmp_path / "data")
    ck1, ck2 = tmp_path / "ck1", tmp_path / "ck2"
    common = ["--data", str(d), "--steps", "2", "--batch", "2", "--threads", "1"]
    assert cli(["train", "deva", "--config", "tiny", "--stage", "1", "--out", str(ck1), *common]) == 0
    assert cli(["train", "deva", "--stage", "2", "--init", str(ck1), "--out", str(ck2), *common]) == 0
    out = capsys.readouterr().out
    assert "step     0 total=" in out and "action=" in out and f"wrote {ck2}" in out
    doc = json.loads((ck2 / "config.json").read_text())
    assert doc["meta"]["stages_done"] == [1, 2] and doc["config"]["name"] == "tiny"
    assert doc["stats"]["action_norm"]["low"][0] == -doc["stats"]["action_norm"]["high"][0]   # symmetric x
    # stage 2 kept the stage-1 decoders
    m1, _, _ = load_checkpoint(ck1)
    m2, stats, _ = load_checkpoint(ck2)
    assert all(torch.equal(a, b) for a, b in zip(m1.depth.state_dict().values(), m2.depth.state_dict().values()))
    assert stats["depth_scale"] > 1.5
    # save/load round trip: same seed, bit-identical actions
    ep = EpisodeInfo("libero_spatial", 0, "t", "put the bowl on the plate", seed=7, episode=0)
    rng = np.random.default_rng(3)
    obs = {"images": {c: rng.integers(0, 256, (256, 256, 3), dtype=np.uint8) for c in CAMS},
           "state": rng.normal(size=8), "instruction": ep.instruction}
    chunks = []
    for _ in range(2):
        pol = DevaPolicy(checkpoint=str(ck2))
        pol.reset(0, ep)
        chunks.append(pol.act([0], [obs])[0])
    assert pol.trained and "warning" not in pol.identity() and pol.identity()["checkpoint"] == str(ck2)
    assert chunks[0].shape == (8, 7) and np.array_equal(chunks[0], chunks[1])


def test_checkpoint_mismatch_names_the_first_tensor(tmp_path):
    import dataclasses

    from deva_bench.models.deva.checkpoint import CheckpointMismatch, load_checkpoint, save_checkpoint
    from deva_bench.models.deva.config import tiny
    from deva_bench.models.deva.model import DevaModel

    cfg = tiny()
    save_checkpoint(tmp_path / "ck", DevaModel(cfg))
    wider = dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, dim=96))
    with pytest.raises(CheckpointMismatch, match=r"tensor 'action\.pos' has shape \(8, 64\), the config's model needs \(8, 96\)"):
        load_checkpoint(tmp_path / "ck", config=wider)
    deeper = dataclasses.replace(cfg, video=dataclasses.replace(cfg.video, blocks=9))
    with pytest.raises(CheckpointMismatch, match=r"tensor 'video\.blocks\.8\..*' .* missing"):
        load_checkpoint(tmp_path / "ck", config=deeper)
    with pytest.raises(UsageError, match="no config.json"):
        load_checkpoint(tmp_path)


def test_train_cli_bad_input_exits_2(tmp_path, capsys):
    assert cli(["train", "gpt", "--stage", "1", "--data", str(tmp_path)]) == 2
    assert "valid: deva" in capsys.readouterr().err
    assert cli(["train", "deva", "--stage", "1", "--data", str(tmp_path / "nope")]) == 2
    assert cli(["train", "deva", "--stage", "1", "--config", "huge", "--data", str(tmp_path)]) == 2
    assert "valid: tiny, paper" in capsys.readouterr().err


def test_projection_and_heatmap_targets():
    from deva_bench.models.deva.targets import gaussian_heatmap, project, to_env_image

    # a camera 2 m in front of the origin looking at it (world → pixel for a 64×64 image, f = 32)
    k = np.array([[32.0, 0, 32], [0, 32.0, 32], [0, 0, 1]])
    p = k @ np.concatenate([np.eye(3), np.array([[0.0], [0.0], [2.0]])], axis=1)
    pix, z = project(np.array([[0.0, 0.0, 0.0], [0.5, -0.25, 0.0]]), p)
    assert np.allclose(pix, [[32, 32], [28, 40]]) and np.allclose(z, 2.0)
    hm = gaussian_heatmap(pix, (64, 64), sigma=2.0)
    assert hm[32, 32] == pytest.approx(1.0) and hm[28, 40] == pytest.approx(1.0) and hm[0, 0] < 1e-6
    assert gaussian_heatmap(np.zeros((0, 2)), (8, 8), 2.0).sum() == 0
    assert to_env_image(hm)[28, 63 - 40] == pytest.approx(1.0)


@pytest.mark.sim
def test_libero_targets_align_with_env_images():
    import mujoco

    import deva_bench
    from deva_bench.models.deva.targets import libero_targets

    env = deva_bench.make("libero_spatial", 0, resolution=(128, 128))
    try:
        env.reset(seed=0, options={"init_state": 0})
        t = libero_targets(env, CAMS, (128, 128))
        assert set(t) == {f"{k}_{c}" for k in ("affordance", "depth") for c in CAMS}
        assert all(v.shape == (128, 128) and v.dtype == np.float32 for v in t.values())
        sim = env.unwrapped.sim.env.sim
        model, data = sim.model._model, sim.data._data
        # ray-cast through pixels of the upright camera image; the env-aligned depth map (mirrored
        # left-right) must agree with the hit distance along the view axis
        for cam in CAMS:
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
            f = 0.5 * 128 / np.tan(np.deg2rad(model.cam_fovy[cid]) / 2)
            rot, pos = data.cam_xmat[cid].reshape(3, 3), data.cam_xpos[cid].copy()
            errs, errs_unmirrored = [], []
            for r in range(8, 128, 24):
                for c in range(8, 128, 24):
                    d_cam = np.array([(c + 0.5 - 64) / f, -(r + 0.5 - 64) / f, -1.0])
                    vec = rot @ (d_cam / np.linalg.norm(d_cam))
                    geom = np.zeros(1, dtype=np.int32)
                    dist = mujoco.mj_ray(model, data, pos, vec, None, 1, -1, geom)
                    if dist < 0:
                        continue
                    z = dist * float(-(rot[:, 2] @ vec))
                    errs.append(abs(t[f"depth_{cam}"][r, 127 - c] - z))
                    errs_unmirrored.append(abs(t[f"depth_{cam}"][r, c] - z))
            assert len(errs) > 15 and np.median(errs) < 0.01, (cam, np.median(errs))
            assert np.median(errs_unmirrored) > np.median(errs)
    finally:
        env.close()
