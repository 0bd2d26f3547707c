"""Lazy rendering in the RoboCasa adapter (issue 14).

THE REAL ROBOCASA ENV IS NOT RUN HERE: RoboCasa (robosuite 1.5 + kitchen assets) cannot be
installed on the project's machines. What runs is ``RoboCasaEnv``'s own code (``_start_episode``,
settle steps, ``step``, ``_cameras_off``, ``_image``, ``_state``, ``_outcome``) with a real robosuite
1.4 env (Lift, two cameras) standing in for the kitchen behind ``self.sim``: a thin adapter gives
it RoboCasa's names (12-dim action, ``robot0_base_to_eef_*`` observables, ``get_ep_meta``). Only the
constructor differs (it would make the kitchen). On a machine with RoboCasa, run
tests/test_robocasa_protocol.py's integration test and the fidelity set with ``--sim-python``.
"""
from __future__ import annotations

import numpy as np
import pytest

from deva_bench.envs.robocasa.env import RoboCasaEnv

CAMERAS = ("agentview", "robot0_eye_in_hand")
STEPS = 12


class KitchenStandIn:
    """A robosuite 1.4 Lift env answering what RoboCasaEnv asks of a RoboCasa kitchen env."""

    def __init__(self):
        import robosuite

        self.rs = robosuite.make("Lift", robots="Panda", controller_configs=robosuite.load_controller_config(
                                     default_controller="OSC_POSE"),  # 7-dim, as RoboCasa's arm action
                                 has_renderer=False, has_offscreen_renderer=True,
                                 use_camera_obs=True, camera_names=list(CAMERAS), camera_heights=64,
                                 camera_widths=64, hard_reset=True, horizon=10**6, ignore_done=True)

    def __getattr__(self, name):  # _observables, _check_success, close: the robosuite env's
        return getattr(self.rs, name)

    @staticmethod
    def _renamed(raw):
        return {**raw, "robot0_base_to_eef_pos": raw["robot0_eef_pos"], "robot0_base_to_eef_quat": raw["robot0_eef_quat"]}

    def reset(self):
        np.random.seed(0)  # robosuite 1.4 places the cube with numpy's global generator
        return self._renamed(self.rs.reset())

    def step(self, action):
        raw, reward, done, info = self.rs.step(np.asarray(action)[:7])  # the padded 12-dim action's arm part
        return self._renamed(raw), reward, done, info

    def get_ep_meta(self):
        return {"lang": "lift the cube"}


class StandInRoboCasaEnv(RoboCasaEnv):
    """RoboCasaEnv with the stand-in kitchen (only ``__init__`` differs from the adapter)."""

    def __init__(self):
        self._setup("robocasa", 0, resolution=(64, 64), cameras=CAMERAS, max_steps=STEPS)
        self.sim = KitchenStandIn()
        self._make_spaces(9)
        self.scene, self.instruction = None, ""


def episode(env, lazy: bool, execute: int = 5):
    """Reset (settle renders skipped iff ``lazy``) then STEPS seeded actions; with ``lazy`` only
    every ``execute``-th step's observation is rendered. Returns the observations and outcomes."""
    env.skip_settle_render = lazy
    obs, info = env.reset(seed=0, options={"episode_key": {"episode": 0, "seed": 0}})
    rng = np.random.default_rng(7)
    out = [(obs, 0.0, False, False, info)]
    for t in range(1, STEPS + 1):
        env.unwrapped.render_next = (not lazy) or t % execute == 0
        out.append(env.step(rng.uniform(-1, 1, 7)))
    return out


@pytest.mark.sim
def test_robocasa_adapter_renders_only_what_is_read_bit_identically(monkeypatch):
    """``render_next = False`` gives an observation without ``images`` (before: RoboCasaEnv ignored
    it and rendered every step); the rendered ones (reset, every 5th step), states, rewards,
    success and info equal the every-step-render episode's, settle renders skipped or not."""
    monkeypatch.setenv("MUJOCO_GL", "egl")
    pytest.importorskip("robosuite")
    env = StandInRoboCasaEnv()
    try:
        eager, lazy = episode(env, lazy=False), episode(env, lazy=True)
    finally:
        env.close()
    assert env.instruction == "lift the cube"
    for t, ((o_ref, *rest_ref), (o, *rest)) in enumerate(zip(eager, lazy)):
        assert set(o_ref["images"]) == set(CAMERAS)
        if t % 5 == 0:
            for cam in CAMERAS:
                np.testing.assert_array_equal(o["images"][cam], o_ref["images"][cam])
        else:
            assert "images" not in o, f"step {t}: an unread observation was rendered"
        np.testing.assert_array_equal(o["state"], o_ref["state"])
        assert rest == rest_ref
    assert eager[-1][3] is True  # truncated at max_steps, in both
