"""EpisodeDataset reads episodes lazily through a bounded cache: the samples the training sampler
draws equal those of the eager loader it replaced, memory held is bounded by the cache, and every
file is still checked before step 0."""
import json
import zipfile

import numpy as np
import pytest

from deva_bench.bench.dataset import write_synthetic
from deva_bench.datasets import npz
from deva_bench.errors import UsageError
from deva_bench.models.deva.data import EpisodeDataset
from deva_bench.models.deva.normalize import Normalizer
from deva_bench.models.deva.targets import tiled_targets
from deva_bench.models.deva.tiling import tile

CAMS = ("agentview", "robot0_eye_in_hand")
LENGTHS = [9, 0, 14, 6, 11, 20, 7]          # one empty episode (skipped), lengths below and above a clip


def eager_reference(directory, cameras, layout, size, future, stride, chunk, norm="minmax", delta_dims=(),
                    target_size=None, contiguous=False):
    """The eager loader EpisodeDataset used before it read lazily (every episode tiled in memory at
    construction), restated as the oracle: (index, stats, sample(i) -> field dict)."""
    episodes = []
    for f in sorted(p for p in directory.glob("*.npz") if not p.name.endswith(".tmp.npz")):
        ep = npz.read_episode(f)
        if len(ep["actions"]) == 0:
            continue
        tiled = {"frames": np.stack([tile([ep[f"images_{c}"][i] for c in cameras], layout, size)
                                     for i in range(len(ep["actions"]))]),
                 **tiled_targets(ep, cameras, layout, size, target_size or size)}
        tiled.update(actions=ep["actions"], state=ep["state"], instruction=ep["instruction"])
        episodes.append(tiled)
    index = [(e, t) for e, ep in enumerate(episodes) for t in range(len(ep["actions"]))]
    has_aff = all("affordance" in ep for ep in episodes)
    has_depth = all("depth" in ep for ep in episodes)
    dd = list(delta_dims)

    def rows(ep):
        if not dd:
            return ep["actions"]
        n = len(ep["actions"])
        idx = np.minimum(np.arange(n)[:, None] + np.arange(chunk)[None], n - 1)
        r = ep["actions"][idx].astype(np.float64)
        r[..., dd] -= ep["state"][:, None, dd]
        return r.reshape(-1, r.shape[-1])
    an = Normalizer.fit(np.concatenate([rows(ep) for ep in episodes]), mode=norm)
    sn = Normalizer.fit(np.concatenate([ep["state"] for ep in episodes]), mode=norm, symmetric=())

    def sample(i):
        e, t = index[i]
        ep = episodes[e]
        n = len(ep["actions"])
        times = [min(t + k * stride, n - 1) for k in range(future + 1)]
        clip = [min(t + k, n - 1) for k in range(future * stride + 1)] if contiguous else times
        acts = ep["actions"][[min(t + k, n - 1) for k in range(chunk)]].astype(np.float64)
        if dd:
            acts[:, dd] -= ep["state"][t][dd]
        return {"frames": ep["frames"][clip], "actions": an.normalize(acts), "state": sn.normalize(ep["state"][t]),
                "instruction": ep["instruction"], "affordance": ep["affordance"][times] if has_aff else None,
                "depth": ep["depth"][times] if has_depth else None,
                "depth_valid": ep["depth_valid"][times] if has_depth else None}
    return index, {"action_norm": an.to_dict(), "state_norm": sn.to_dict()}, sample


def assert_same(got, want, where):
    for key, w in want.items():
        g = getattr(got, key)
        if w is None or isinstance(w, str):
            assert g == w, (where, key)
        else:
            assert g.dtype == w.dtype and g.shape == w.shape and np.array_equal(g, w, equal_nan=True), (where, key)


CONFIGS = {   # per-frame strided clips at full target size; contiguous clips, H/4 targets, delta dims, percentile
    "strided": dict(size=(32, 64), future=2, stride=4, chunk=8),
    "contiguous": dict(size=(32, 64), future=2, stride=3, chunk=5, target_size=(8, 16), contiguous=True,
                       delta_dims=(0, 1, 2), norm="percentile"),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_every_sample_the_sampler_draws_equals_the_eager_loaders(tmp_path, name):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from deva_bench.models.deva.sampler import BatchSampler

    kw = CONFIGS[name]
    d = write_synthetic(tmp_path / "d", len(LENGTHS), LENGTHS, size=32, seed=3)
    index, stats, want = eager_reference(d, CAMS, "libero", kw["size"], kw["future"], kw["stride"], kw["chunk"],
                                         kw.get("norm", "minmax"), kw.get("delta_dims", ()), kw.get("target_size"),
                                         kw.get("contiguous", False))
    (h, w), (th, tw) = kw["size"], kw.get("target_size") or kw["size"]
    one_episode_mb = 20 * (h * w * 3 + 3 * th * tw * 4) / 2 ** 20   # the longest episode's tiled frames + maps
    ds = EpisodeDataset(d, CAMS, "libero", kw["size"], kw["future"], kw["stride"], kw["chunk"],
                        norm=kw.get("norm", "minmax"), delta_dims=kw.get("delta_dims", ()),
                        target_size=kw.get("target_size"), contiguous=kw.get("contiguous", False),
                        cache_mb=1.5 * one_episode_mb)
    assert ds.index == index and json.loads(json.dumps(ds.stats())) == json.loads(json.dumps(stats))
    assert len(ds.episodes) == len(LENGTHS) - 1 and ds.has_affordance and ds.has_depth
    drawn = []
    real = ds.samples
    ds.samples = lambda idx: drawn.extend(zip(idx, real(idx))) or [s for _, s in drawn[-len(idx):]]
    train, _ = ds.split(0.2, seed=0)
    sampler = BatchSampler(ds, train, batch=3, seed=7, accumulate=2)
    for step in range(25):
        sampler(step)
    assert len(drawn) == 25 * 6
    for i, s in drawn:
        assert_same(s, want(i), (name, i))
    # the cache stayed small and episodes were evicted and read again, each read equal to the first
    assert ds.cache.misses > len(ds.episodes) and len(ds.cache.items) <= 2
    assert ds.cache.bytes <= 1.5 * one_episode_mb * 2 ** 20 or len(ds.cache.items) == 1


def test_unbounded_cache_keeps_every_episode_and_the_bound_keeps_one(tmp_path):
    d = write_synthetic(tmp_path / "d", 5, 8, size=32)
    every = EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8, cache_mb=None)
    small = EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8, cache_mb=0)
    for i in range(len(every)):
        assert_same(small.sample(i), vars(every.sample(i)), i)
    assert len(every.cache.items) == 5 and every.cache.misses == 5
    assert len(small.cache.items) == 1 and small.cache.misses == 5     # in index order: one read per episode
    # a batch reads its missing episodes in threads: the same samples, the batch's episodes held while cut
    threaded = EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8, cache_mb=0, read_threads=4)
    batch = [39, 0, 17, 8, 9, 25, 38]
    for i, s in zip(batch, threaded.samples(batch)):
        assert_same(s, vars(every.sample(i)), i)
    assert threaded.cache.misses == 5 and len(threaded.cache.items) == 1


def _corrupt_member(path, member):
    """Flip a byte in the middle of ``member``'s compressed data (its CRC no longer matches)."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    with open(path, "r+b") as f:
        f.seek(info.header_offset + 26)
        name_len, extra_len = np.frombuffer(f.read(4), dtype="<u2")
        at = info.header_offset + 30 + int(name_len) + int(extra_len) + info.compress_size // 2
        f.seek(at)
        byte = f.read(1)
        f.seek(at)
        f.write(bytes([byte[0] ^ 0xFF]))


def test_a_corrupt_image_member_fails_up_front_with_a_one_line_error(tmp_path, capsys):
    """Only actions and states stay in memory, so the check reads every member the training reads:
    a damaged image stream in the last file is a one-line error before step 0, not a crash mid-run."""
    pytest.importorskip("torch")
    from deva_bench.cli import main as cli

    d = write_synthetic(tmp_path / "d", 3, 12, size=32)
    last = sorted(d.glob("*.npz"))[-1]
    _corrupt_member(last, "images_robot0_eye_in_hand.npy")
    with pytest.raises(UsageError, match=rf"{last.name}: not a readable npz episode"):
        EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8)
    out = tmp_path / "ck"
    assert cli(["train", "deva", "--stage", "1", "--data", str(d), "--steps", "2", "--out", str(out),
                "--set", "tokenizer.steps=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and last.name in err[0] and "not a readable npz episode" in err[0]
    assert not (out / "history.jsonl").exists()


def test_bad_depth_or_untileable_images_in_any_file_fail_at_construction(tmp_path):
    d = write_synthetic(tmp_path / "d", 3, 10, size=32)
    files = sorted(d.glob("*.npz"))
    ep = npz.read_episode(files[2])
    ep["depth_agentview"] = (ep["depth_agentview"].astype(np.float32) * 3.0).astype(np.float16)   # metres, not [0, 1]
    npz.save_arrays(files[2], {**ep, "instruction": np.array(ep["instruction"])})
    with pytest.raises(UsageError, match=rf"{files[2].name}: 'depth_agentview' is not relative depth"):
        EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8)
    ep = npz.read_episode(files[1])
    ep["images_agentview"] = ep["images_agentview"][..., 0]                  # (T, H, W): no colour axis
    npz.save_arrays(files[1], {**ep, "instruction": np.array(ep["instruction"])})
    with pytest.raises(UsageError, match=rf"{files[1].name}: its images / maps do not tile into libero"):
        EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8)


def test_a_member_that_is_not_an_array_is_a_one_line_error(tmp_path):
    d = write_synthetic(tmp_path / "d", 2, 6, size=32)
    with zipfile.ZipFile(sorted(d.glob("*.npz"))[0], "a") as z:
        z.writestr("notes.txt", "not an array")
    with pytest.raises(UsageError, match=r"not a readable npz episode \(member 'notes.txt' is not an npy array\)"):
        EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8)


def test_a_file_changed_after_the_check_is_an_error_not_other_data(tmp_path):
    d = write_synthetic(tmp_path / "d", 2, 10, size=32)
    ds = EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8, cache_mb=0)
    write_synthetic(tmp_path / "other", 1, 12, size=32, seed=9)
    next((tmp_path / "other").glob("*.npz")).replace(ds.files[1])        # another episode, same name
    ds.sample(0)
    with pytest.raises(UsageError, match=rf"{ds.files[1].name}: changed on disk since the dataset was checked"):
        ds.sample(len(ds) - 1)


def test_files_line_up_with_episodes_when_an_episode_is_empty(tmp_path):
    """``files[e]`` is the file of ``episodes[e]`` (the guidance figure reads both); an empty
    episode before others used to shift them apart."""
    d = write_synthetic(tmp_path / "d", 3, [0, 5, 7], size=32)
    ds = EpisodeDataset(d, CAMS, "libero", (32, 64), 2, 4, 8)
    assert len(ds.files) == len(ds.episodes) == 2
    for e, f in enumerate(ds.files):
        assert len(ds.episodes[e]["actions"]) == len(npz.read_episode(f)["actions"])


def test_bench_dataset_memory_runs_both_modes_on_the_same_samples(tmp_path, capsys):
    from deva_bench.cli import main as cli

    args = ["bench", "--mode", "dataset-memory", "--arg", "episodes=5", "--arg", "steps=8", "--arg", "size=32",
            "--arg", "frame=32x64", "--arg", "target=8x16", "--arg", "draws=30", "--arg", "cache_mb=0.01"]
    assert cli(args + ["--json", str(tmp_path / "r.json")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["same_samples"] and r["eager"]["digest"] == r["lazy"]["digest"]
    assert r["eager"]["cached_episodes"] == r["eager"]["episodes"] == 5 and r["lazy"]["cached_episodes"] == 1
    assert r["ratio_eager_over_lazy"] == round(r["peak_rss_mb"]["eager"] / r["peak_rss_mb"]["lazy"], 2)
    capsys.readouterr()
    assert cli(["bench", "--mode", "dataset-memory", "--arg", "frame=64"]) == 2
    assert "is not HxW" in capsys.readouterr().err
