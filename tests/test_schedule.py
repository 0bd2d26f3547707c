import pytest

from deva_bench.errors import UsageError
from deva_bench.protocol import load_suite, resolve_suites
from deva_bench.runner.schedule import Selection, episode_keys, parse_shard, parse_tasks, shard


def test_full_protocol_size_and_order():
    keys = episode_keys(resolve_suites("libero"), Selection())
    assert len(keys) == 4 * 10 * 3 * 50  # 6,000 episodes
    assert len(set(keys)) == len(keys)
    assert keys[0].id == "libero_spatial/t0/s0/e0" and keys[1].id == "libero_spatial/t0/s0/e1"
    assert keys == episode_keys(resolve_suites("libero"), Selection())


def test_shards_partition_keys():
    keys = episode_keys([load_suite("libero_goal")], Selection(rollouts=7))
    parts = [shard(keys, i, 3) for i in range(3)]
    assert sorted(k for p in parts for k in p) == sorted(keys)
    assert not set(parts[0]) & set(parts[1])
    assert parse_shard("1/3") == (1, 3)
    for bad in ("3/3", "x", "1/0"):
        with pytest.raises(UsageError):
            parse_shard(bad)


def test_parse_tasks():
    assert parse_tasks("all", 10, "s") is None
    assert parse_tasks("0,3", 10, "s") == (0, 3)
    assert parse_tasks("2-4", 10, "s") == (2, 3, 4)
    with pytest.raises(UsageError, match="valid 0..9"):
        parse_tasks("10", 10, "s")
    with pytest.raises(UsageError):
        parse_tasks("a,b", 10, "s")


def test_parse_tasks_by_name():
    """`--tasks lift_pot`, `--tasks drawer-close-v3,button-press-topdown-v3`: names as well as indices."""
    yam, mt10 = load_suite("yam"), load_suite("metaworld_mt10")
    assert parse_tasks("lift_pot", yam.n_tasks, "yam", names=yam.tasks) == (1,)
    assert parse_tasks("drawer-close-v3,button-press-topdown-v3", mt10.n_tasks, mt10.name, names=mt10.tasks) == (5, 6)
    assert parse_tasks("0,lift_pot,1-2", yam.n_tasks, "yam", names=yam.tasks) == (0, 1, 2)
    with pytest.raises(UsageError, match="unknown task 'lift_pt' in yam. Did you mean 'lift_pot'"):
        parse_tasks("lift_pt", yam.n_tasks, "yam", names=yam.tasks)
    with pytest.raises(UsageError, match="Did you mean 'drawer-close-v3'"):
        parse_tasks("drawer-close-v2", mt10.n_tasks, mt10.name, names=mt10.tasks)
    with pytest.raises(UsageError, match="start is after end"):
        parse_tasks("4-2", 10, "s")


def test_run_with_task_names_selects_those_keys():
    from deva_bench.runner.run import RunConfig, expand_keys

    mt10 = load_suite("metaworld_mt10")
    keys = expand_keys(RunConfig("metaworld_mt10", "zero", tasks="drawer-close-v3,button-press-topdown-v3",
                                 rollouts=1, seeds=(0,)), [mt10])
    assert [k.task for k in keys] == [5, 6]


def test_run_with_a_misspelt_task_is_one_line(tmp_path, capsys):
    from deva_bench.cli import main

    assert main(["run", "yam", "--policy", "zero", "--tasks", "lift_pt", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Did you mean 'lift_pot'" in err[0] and not (tmp_path / "r").exists()
