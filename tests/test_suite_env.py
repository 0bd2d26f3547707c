"""SuiteEnv base: class-level hooks the runner uses instead of inspecting constructors, entry points
that must be SuiteEnv subclasses (issue 13, defects 10 and 13), the old ``preflight:`` key, and the
base's episode mechanics (settle steps, step cap, info keys) on a small pure-numpy suite env that
runs through the real CLI (no simulator needed)."""
import json
import subprocess
import textwrap

import numpy as np
import pytest
from conftest import REPO, cli_env, deva_cmd
from gymnasium import spaces

from deva_bench.envs.base import SuiteEnv, suite_env_class
from deva_bench.envs.check import check_env
from deva_bench.envs.keys import EPISODE_EXTRA, SUCCESS
from deva_bench.errors import UsageError
from deva_bench.protocol import catalog, load_suite


class ToyEnv(SuiteEnv):
    """A point on a line moved by the action; camera 'top' shows it as one bright pixel."""

    SIMULATOR = "toy"
    FAST_RENDER = False
    LAZY_RENDER = True

    def __init__(self, suite="toy", task=0, resolution=None, cameras=None, max_steps=None, render_mode="rgb_array"):
        self._setup(suite, task, resolution=resolution, cameras=cameras, max_steps=max_steps, render_mode=render_mode)
        self.instruction = f"reach {self.task_name}"
        self.goal = 0.5 + 0.1 * self.task_index
        self.renders = 0  # camera renders so far
        self._off = False
        self._make_spaces(1, goal=spaces.Box(-np.inf, np.inf, (1,), np.float64))

    def _start_episode(self, seed, options):
        self.pos = float(np.random.default_rng(seed).uniform(-0.1, 0.1))
        return self._render_raw

    def _render_raw(self):
        img = None
        if not self._off:
            self.renders += 1
            img = np.zeros((self.height, self.width, 3), np.uint8)
            img[0, min(int(abs(self.pos) * self.width), self.width - 1)] = 255
        return {"pos": self.pos, "img": img}

    def _cameras_off(self, enabled):
        env = self

        class Off:
            def __enter__(self):
                env._off = enabled

            def __exit__(self, *exc):
                env._off = False

        return Off()

    def _sim_step(self, action):
        self.pos += 0.1 * float(action[0])
        return self._render_raw(), None

    def _outcome(self, _):
        success = abs(self.pos - self.goal) < 0.05
        return float(success), success, self._info(success)

    def _image(self, raw, camera):
        return raw["img"] if raw["img"] is not None else np.zeros((self.height, self.width, 3), np.uint8)

    def _state(self, raw):
        return np.array([raw["pos"]])

    def _observation(self, raw):
        return {**super()._observation(raw), "goal": np.array([self.goal])}

    def _episode_extra(self):
        return {"goal": self.goal}

    def _protocol_details(self):
        return {"goal": self.goal}


TOY_SUITE = """
defaults:
  simulator: toy
  env_entry_point: "test_suite_env:ToyEnv"
  settle_steps: 3
  settle_action: [0, 0]
  cameras: [top]
  resolution: [8, 8]
  rollouts_per_task: 2
  seeds: [0]
  init_state: none
  action_dim: 2
suites:
  toy:
    max_steps: 6
    tasks: [a, b]
"""


@pytest.fixture
def suites(tmp_path, monkeypatch):
    """A suites folder of our own (``DEVA_SUITES_DIR``); ``write(extra_yaml)`` adds a suite file."""
    d = tmp_path / "suites"
    d.mkdir()
    (d / "toy.yaml").write_text(TOY_SUITE)
    monkeypatch.setenv("DEVA_SUITES_DIR", str(d))

    def write(name, text):
        (d / f"{name}.yaml").write_text(textwrap.dedent(text))
        return d

    write.dir = d
    return write


def _bad_suite(entry, preflight=None):
    return f"""
    defaults:
      simulator: toy
      env_entry_point: "{entry}"
      {f'preflight: "{preflight}"' if preflight else ''}
      action_dim: 2
      init_state: none
      seeds: [0]
      rollouts_per_task: 1
    suites:
      bad:
        max_steps: 3
        tasks: [a]
    """


def _run(args, tmp_path, suites_dir, **env):
    return subprocess.run([*deva_cmd(), *args], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
                          env=cli_env(DEVA_SUITES_DIR=suites_dir, **env), cwd=tmp_path)


# -- the base's mechanics ------------------------------------------------------------------------
def test_base_settles_caps_and_names_info_keys(suites):
    env = ToyEnv("toy", 1, max_steps=4)
    obs, info = env.reset(seed=0)
    assert env.renders == 1  # 3 settle steps, cameras off until the last one
    assert env.observation_space.contains(obs) and obs["instruction"] == "reach b"
    assert info[SUCCESS] is False and info["steps"] == 0 and info[EPISODE_EXTRA] == {"goal": 0.6}
    assert env.action_space == spaces.Box(-1, 1, (2,), np.float32)
    flags = [env.step(np.zeros(2))[2:4] for _ in range(4)]
    assert flags == [(False, False)] * 3 + [(False, True)]  # truncated exactly at the cap
    env.skip_settle_render = False
    env.reset(seed=0)
    assert env.renders == 1 + 4 + 4  # + 4 steps + start and 3 settle steps, all rendered now
    assert env.protocol_record() == {"max_steps": 4, "settle_steps": 3, "cameras": ["top"], "goal": 0.6}
    assert all(c.ok for c in check_env(env, seed=1, init_state=None)), check_env(env, seed=1, init_state=None)


def test_tasks_by_index_or_name_and_bad_caps(suites):
    assert ToyEnv("toy", "b").task_index == 1 and ToyEnv("toy", "0").task_name == "a"
    for bad in (2, -1, "c", None):
        with pytest.raises(UsageError, match="not in toy: valid 0..1 or a, b"):
            ToyEnv("toy", bad)
    with pytest.raises(UsageError, match="max_steps must be >= 1, got -5"):
        ToyEnv("toy", 0, max_steps=-5)
    from deva_bench.envs.yam.env import YamEnv

    with pytest.raises(UsageError, match="suite 'toy' is not a yam suite"):
        YamEnv("toy", 0)  # refused before any simulator is made


def test_success_terminates_and_cameras_are_selectable(suites):
    env = ToyEnv("toy", 0, cameras=())
    obs, _ = env.reset(seed=3)
    assert obs["images"] == {} and env.render() is None
    for _ in range(20):
        obs, reward, term, trunc, info = env.step(np.array([1.0, 0.0]) if obs["state"][0] < 0.5 else np.zeros(2))
        if term:
            break
    assert term and not trunc and reward == 1.0 and info[SUCCESS] is True


def test_render_next_false_gives_no_images_for_that_step_only(suites):
    env = ToyEnv("toy", 0)
    env.reset(seed=0)
    n = env.renders
    env.render_next = False
    obs, _, _, _, info = env.step(np.array([1.0, 0.0]))
    assert "images" not in obs and env.renders == n and env.render() is None  # no blank frame passed on
    assert env.render_next is True and obs["state"].shape == (1,) and SUCCESS in info and info["steps"] == 1
    obs, *_ = env.step(np.zeros(2))
    assert set(obs["images"]) == {"top"} and env.renders == n + 1 and env.render() is not None

    class Eager(ToyEnv):
        LAZY_RENDER = False  # a class that cannot skip renders ignores the flag

    env = Eager("toy", 0)
    env.reset(seed=0)
    env.render_next = False
    assert set(env.step(np.zeros(2))[0]["images"]) == {"top"}


# -- class-level hooks: what the runner asks instead of inspecting constructors -------------------
def test_env_kwargs_hooks_of_the_shipped_suites():
    from deva_bench.envs.libero.env import LiberoEnv
    from deva_bench.envs.metaworld.env import MetaWorldEnv
    from deva_bench.envs.robocasa.env import RoboCasaEnv
    from deva_bench.envs.yam.env import YamEnv

    lib, mw, yam, rc = (load_suite(n) for n in ("libero_spatial", "metaworld_mt10", "yam", "robocasa"))
    assert LiberoEnv.env_kwargs(lib, cameras=("agentview",), fast_render=True, max_steps=7) == \
        {"max_steps": 7, "cameras": ("agentview",), "fast_render": True}
    assert MetaWorldEnv.env_kwargs(mw, fast_render=True) == {"fast_render": True}
    assert RoboCasaEnv.env_kwargs(rc, cameras=("robot0_eye_in_hand",)) == {}  # robosuite.make gets the suite's
    with pytest.raises(UsageError, match="--fast-render is not supported by suite 'yam'"):
        YamEnv.env_kwargs(yam, fast_render=True)
    assert "hard" in LiberoEnv.reset_description(lib) and "soft" in YamEnv.reset_description(yam)
    assert MetaWorldEnv.assets_status(mw) == {}
    for name, proto in catalog().suites.items():
        cls = suite_env_class(proto)
        assert issubclass(cls, SuiteEnv) and cls.SIMULATOR == proto.simulator, name


@pytest.mark.parametrize("entry, message", [
    ("os:system", "is not a deva_bench.envs.base.SuiteEnv subclass"),
    ("deva_bench_no_such_module.env:Env", "no module named 'deva_bench_no_such_module'"),
    ("deva_bench.envs.libero.env:LiberoEnv", "serves simulator 'libero'"),
    ("deva_bench.envs.libero.env", "expected 'module:Attr'"),
])
def test_entry_point_must_be_a_suite_env_class(suites, entry, message):
    suites("bad", _bad_suite(entry))
    with pytest.raises(UsageError, match=message):
        suite_env_class(load_suite("bad"))


# -- defects 10 and 13 through the CLI: one line, exit 2, nothing written, nothing called ---------
MARKER_MODULE = """
import os, pathlib

def touch(*args, **kwargs):
    pathlib.Path(os.environ["DEVA_TEST_MARK"]).write_text("called")

class Env:
    def __init__(self, *args, **kwargs):
        touch()
"""


@pytest.mark.parametrize("entry, preflight, message", [
    ("os:system", None, "SuiteEnv subclass"),
    ("deva_marker_mod:Env", None, "SuiteEnv subclass"),
    ("deva_marker_mod:touch", None, "SuiteEnv subclass"),
    ("no_such_module_anywhere:Env", None, "no module named 'no_such_module_anywhere'"),
    ("test_suite_env:ToyEnv", "deva_marker_mod:touch", "not a known check"),
    ("test_suite_env:ToyEnv", "os:system", "not a known check"),
])
def test_bad_entry_point_or_preflight_is_one_line_exit_2(suites, tmp_path, entry, preflight, message):
    (tmp_path / "deva_marker_mod.py").write_text(MARKER_MODULE)
    mark = tmp_path / "mark"
    d = suites("bad", _bad_suite(entry, preflight))
    out = tmp_path / "run"
    r = _run(["run", "bad", "--policy", "zero", "--out", str(out), "--no-progress"], tmp_path, d,
             DEVA_TEST_MARK=mark, PYTHONPATH=f"{tmp_path}:{REPO / 'tests'}")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert not out.exists() and not mark.exists()
    r = _run(["check", "bad"], tmp_path, d, DEVA_TEST_MARK=mark, PYTHONPATH=f"{tmp_path}:{REPO / 'tests'}")
    if preflight is None:  # check makes the env (no preflight): the entry point is refused the same way
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr
    assert not mark.exists()


def test_toy_suite_runs_end_to_end_on_the_base(suites, tmp_path):
    out = tmp_path / "run"
    r = _run(["run", "toy", "--policy", "zero", "--max-steps", "4", "--out", str(out), "--no-progress"], tmp_path,
             suites.dir)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(x["error"] is None and x["steps"] == 4 and not x["success"] for x in rows)
    man = json.loads((out / "manifest.json").read_text())
    assert man["env_protocol"]["toy"]["max_steps"] == 4 and man["execution"]["env_kwargs"]["toy"] == {"max_steps": 4}
    assert man["execution"]["resets"]["toy"] == "env.reset() each episode (simulator default)"
    r = _run(["run", "toy", "--policy", "zero", "--fast-render", "--out", str(tmp_path / "fr"), "--no-progress"],
             tmp_path, suites.dir)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--fast-render is not supported by suite 'toy'" in r.stderr
    assert not (tmp_path / "fr").exists()
    r = _run(["check", "toy", "--max-steps", "3"], tmp_path, suites.dir)
    assert r.returncode == 0 and "7/7 checks passed" in r.stdout, r.stdout + r.stderr
