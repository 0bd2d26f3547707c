"""The sim-python mechanism: a suite's env in a worker under another interpreter, over a pipe
with the documented frame format (no pickle). The worker runs Meta-World for real."""
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deva_bench.envs.subprocess import wire
from deva_bench.envs.subprocess.client import SubprocessEnv, WorkerError
from deva_bench.envs.subprocess.factory import make_suite_env, sim_python_for
from deva_bench.errors import UsageError
from deva_bench.protocol import load_suite
from deva_bench.runner.run import RunConfig, run_evaluation
from deva_bench.store import read_episodes


def _roundtrip(msg):
    r, w = os.pipe()
    try:
        wire.write_message(w, msg)
        return wire.read_message(r, timeout=5)
    finally:
        os.close(r)
        os.close(w)


def test_frames_carry_nested_arrays_of_every_allowed_dtype():
    msg = {"obs": {"images": {"cam": np.arange(12, dtype=np.uint8).reshape(2, 2, 3)},
                   "state": np.array([1.5, -2.0]), "mask": np.array([True, False])},
           "reward": np.float32(0.5), "n": np.int64(3), "t": (1, 2), "text": "hi", "none": None,
           "odd": object.__name__}
    out = _roundtrip(msg)
    assert out["obs"]["images"]["cam"].dtype == np.uint8 and out["obs"]["images"]["cam"].shape == (2, 2, 3)
    assert np.array_equal(out["obs"]["images"]["cam"], msg["obs"]["images"]["cam"])
    assert out["obs"]["state"].dtype == np.float64 and out["obs"]["mask"].dtype == bool
    assert out["reward"] == 0.5 and out["n"] == 3 and out["t"] == [1, 2] and out["none"] is None


def test_frames_refuse_disallowed_dtypes_and_truncated_input():
    header = b'{"msg": {"__ndarray__": 0}, "arrays": [{"dtype": "|O", "shape": [1]}]}'
    r, w = os.pipe()
    os.write(w, struct.pack(">I", len(header)) + header)
    os.close(w)
    with pytest.raises(wire.WireError, match="not allowed"):
        wire.read_message(r, timeout=5)
    os.close(r)
    r, w = os.pipe()
    os.write(w, wire.encode({"a": np.zeros(10)})[:-8])
    os.close(w)
    with pytest.raises(wire.WireError, match="closed"):
        wire.read_message(r, timeout=5)
    os.close(r)


def test_interpreter_resolution_order(monkeypatch):
    proto = load_suite("metaworld_mt10")
    monkeypatch.delenv("DEVA_SIM_PYTHON", raising=False)
    monkeypatch.delenv("DEVA_SIM_PYTHON_METAWORLD_MT10", raising=False)
    assert sim_python_for(proto) is None
    monkeypatch.setenv("DEVA_SIM_PYTHON", "/a/python")
    assert sim_python_for(proto) == "/a/python"
    monkeypatch.setenv("DEVA_SIM_PYTHON_METAWORLD_MT10", "/b/python")
    assert sim_python_for(proto) == "/b/python" and sim_python_for(proto, "/c/python") == "/c/python"


@pytest.mark.sim
def test_runner_through_a_worker_matches_in_process(tmp_path, monkeypatch):
    pytest.importorskip("metaworld")
    cfg = RunConfig(suite="metaworld_mt10", policy="scripted", tasks="0", rollouts=2)
    local = read_episodes(run_evaluation(cfg, out=tmp_path / "local", progress=False))
    monkeypatch.setenv("DEVA_SIM_PYTHON", sys.executable)
    remote_dir = run_evaluation(cfg, out=tmp_path / "remote", progress=False)
    remote = read_episodes(remote_dir)
    assert [(r.success, r.steps) for r in remote] == [(r.success, r.steps) for r in local]
    assert all(r.success for r in remote) and not any(r.error for r in remote)
    import json

    record = json.loads((remote_dir / "manifest.json").read_text())["env_protocol"]["metaworld_mt10"]
    assert record["sim_python"] == sys.executable and record["worker_versions"]["metaworld"] == "3.1.1"


@pytest.mark.sim
def test_worker_errors_reach_the_runner_as_errors():
    pytest.importorskip("metaworld")
    with pytest.raises(UsageError, match="task 99 not in metaworld_mt10: valid 0..9"):
        SubprocessEnv("metaworld_mt10", 99, python=sys.executable)
    env = make_suite_env("metaworld_mt10", 0, sim_python=sys.executable, cameras=())
    try:
        obs, _ = env.reset(seed=0, options={"init_state": 0})
        assert obs["sim_obs"].shape == (39,) and env.observation_space["state"].shape == (4,)
        with pytest.raises(WorkerError, match="ValueError"):
            env.step(np.zeros(3))  # wrong action size: the worker env raises, the worker lives on
        env.step(np.zeros(4))
        env._proc.kill()
        with pytest.raises(WorkerError, match="exited"):
            env.step(np.zeros(4))
    finally:
        env.close()
    with pytest.raises(UsageError, match="does not exist"):
        SubprocessEnv("metaworld_mt10", 0, python="/nonexistent/python")


SEPARATE_VENV = Path(os.environ.get("DEVA_TEST_SIM_VENV", "/tmp/deva-bench-test-simvenv"))
SEPARATE_REQS = ["numpy==2.2.6", "pyyaml", "gymnasium==1.4.0", "mujoco==3.3.0", "metaworld==3.1.1", "packaging"]


def _separate_venv() -> Path:
    """A venv that cannot see ours (no system site packages), with only Meta-World's stack; kept
    between runs (~45 s and ~370 MB to build)."""
    py = SEPARATE_VENV / "bin" / "python"
    stamp = SEPARATE_VENV / "deva-reqs.txt"
    if py.exists() and stamp.exists() and stamp.read_text() == "\n".join(SEPARATE_REQS):
        return py
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(SEPARATE_VENV)], check=True)
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", *SEPARATE_REQS], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"could not build the separate venv (no package index?): {r.stderr.strip()[-300:]}")
    stamp.write_text("\n".join(SEPARATE_REQS))
    return py


@pytest.mark.sim
@pytest.mark.slow
def test_a_genuinely_separate_venv_runs_the_suite(tmp_path, monkeypatch):
    py = _separate_venv()
    probe = subprocess.run([str(py), "-c", "import deva_bench"], capture_output=True, cwd="/")
    assert probe.returncode != 0  # it really does not see our venv or our package
    monkeypatch.setenv("DEVA_SIM_PYTHON", str(py))
    run_dir = run_evaluation(RunConfig(suite="metaworld_mt10", policy="scripted", tasks="0", rollouts=1),
                             out=tmp_path / "run", progress=False)
    (res,) = read_episodes(run_dir)
    assert res.success and res.error is None
    import json

    record = json.loads((run_dir / "manifest.json").read_text())["env_protocol"]["metaworld_mt10"]
    assert record["worker_versions"]["executable"] == str(py) and "robosuite" not in record["worker_versions"]
