import json

from deva_bench.store import EpisodeStore, read_episodes
from deva_bench.types import EpisodeKey, EpisodeResult


def _r(i, success=True, error=None):
    return EpisodeResult(EpisodeKey("libero_spatial", 0, 0, i), success, 10 + i, 1.5, i, error)


def test_append_and_read_back(tmp_path):
    with EpisodeStore(tmp_path) as s:
        s.append(_r(0))
        s.append(_r(1, False, "RuntimeError: boom"))
    res = {r.key.id: r for r in read_episodes(tmp_path)}
    assert res["libero_spatial/t0/s0/e0"].success and res["libero_spatial/t0/s0/e0"].steps == 10
    assert res["libero_spatial/t0/s0/e1"].error == "RuntimeError: boom"
    line = json.loads((tmp_path / "episodes.jsonl").read_text().splitlines()[1])
    assert line["failure_reason"] == "RuntimeError: boom" and line["init_state"] == 1


def test_torn_last_line_is_dropped_and_repaired(tmp_path):
    with EpisodeStore(tmp_path) as s:
        s.append(_r(0))
    with open(tmp_path / "episodes.jsonl", "ab") as f:
        f.write(b'{"key": "libero_spatial/t0/s0/e1", "succ')  # killed mid-write
    assert [r.key.episode for r in read_episodes(tmp_path)] == [0]
    with EpisodeStore(tmp_path) as s:
        s.append(_r(2))
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(x) for x in lines)
    assert sorted(r.key.episode for r in read_episodes(tmp_path)) == [0, 2]


def test_move_aside_keeps_every_earlier_folder_under_the_first_free_number(tmp_path):
    from deva_bench.store.aside import move_aside

    assert move_aside(tmp_path / "missing", "stale") is None
    for n in (1, 2):
        (tmp_path / "run").mkdir()
        (tmp_path / "run" / "episodes.jsonl").write_text(f"{n}\n")
        assert move_aside(tmp_path / "run", "stale") == tmp_path / f"run.stale-{n}"
    assert not (tmp_path / "run").exists()
    assert [(tmp_path / f"run.stale-{n}" / "episodes.jsonl").read_text() for n in (1, 2)] == ["1\n", "2\n"]
