"""The one official-style LIBERO loop the benchmarks compare the harness against: what a hand-written
openpi / OpenVLA-OFT evaluation script does. ``OffScreenRenderEnv(bddl_file_name, camera_heights,
camera_widths)`` with the library's defaults otherwise (agentview + wrist camera, OSC_POSE, 20 Hz,
hard resets), then per episode ``seed``, ``reset``, ``set_init_state``, the settle steps with the
settle action (all rendered), and up to ``max_steps`` steps, each building both images (flipped
``[::-1, ::-1]``) and the state, whether or not the policy reads them."""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping

import numpy as np

CAMERAS = ("agentview", "robot0_eye_in_hand")  # hf-libero's default camera_names


def official_libero_loop(proto, task: int, episodes: int, max_steps: int, seed: int,
                         act: Callable[[int, Mapping[str, Any]], np.ndarray],
                         on_episode_start: Callable[[int], None] | None = None,
                         after_episode: Callable[[], Any] | None = None) -> dict[str, Any]:
    """Run ``episodes`` episodes of ``proto.tasks[task]``; ``act(episode, obs)`` gives each step's
    action (``on_episode_start(episode)`` runs after the settle steps). Returns per episode its start
    and end (``perf_counter``), steps, and whatever ``after_episode()`` returned (e.g. RSS)."""
    from deva_bench.envs.libero.loader import import_libero, load_init_states, task_files

    files = task_files(proto.name, proto.tasks[task])
    init_states = load_init_states(str(files.init_states))
    h, w = proto.resolution
    env = import_libero().OffScreenRenderEnv(bddl_file_name=str(files.bddl), camera_heights=h, camera_widths=w)
    settle = np.asarray(proto.settle_action, dtype=np.float64)
    starts, ends, steps, after = [], [], [], []
    try:
        for i in range(episodes):
            starts.append(time.perf_counter())
            env.seed(seed)
            env.reset()
            raw = env.set_init_state(init_states[proto.init_state_index(i)])
            for _ in range(proto.settle_steps):
                raw, _, _, _ = env.step(settle.copy())
            if on_episode_start is not None:
                on_episode_start(i)
            n = 0
            for n in range(1, max_steps + 1):
                obs = {"images": {c: np.ascontiguousarray(raw[f"{c}_image"][::-1, ::-1]) for c in CAMERAS},
                       "state": np.concatenate([raw["robot0_eef_pos"], raw["robot0_eef_quat"],
                                                raw["robot0_gripper_qpos"]])}
                raw, _, done, _ = env.step(np.asarray(act(i, obs), dtype=np.float64))
                if done:
                    break
            ends.append(time.perf_counter())
            steps.append(n)
            if after_episode is not None:
                after.append(after_episode())
    finally:
        env.close()
    return {"starts": starts, "ends": ends, "steps": steps, "after": after}
