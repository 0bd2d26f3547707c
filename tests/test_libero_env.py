"""Real LIBERO: every suite's task 0 creates, resets from an init state and steps; determinism;
success detection from a sim state where the goal holds."""
import numpy as np
import pytest

import deva_bench
from deva_bench.envs.check import check_env
from deva_bench.envs.libero.loader import instruction_from_task_name
from deva_bench.errors import UsageError

pytestmark = pytest.mark.sim
SUITES = ["libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90"]


@pytest.fixture(scope="module")
def spatial_env():
    env = deva_bench.make("libero_spatial", 0, max_steps=4)
    yield env
    env.close()


@pytest.mark.parametrize("suite", SUITES)
def test_task0_creates_resets_steps(suite):
    env = deva_bench.make(suite, 0, resolution=(128, 128))
    try:
        obs, info = env.reset(seed=0, options={"init_state": 1})
        assert env.observation_space.contains(obs)
        assert set(obs["images"]) == {"agentview", "robot0_eye_in_hand"}
        assert obs["images"]["agentview"].shape == (128, 128, 3) and obs["images"]["agentview"].dtype == np.uint8
        assert obs["state"].shape == (8,) and np.all(np.isfinite(obs["state"]))
        assert info["init_state"] == 1 and info["success"] is False
        assert obs["instruction"] == instruction_from_task_name(deva_bench.load_suite(suite).tasks[0])
        o2, r, term, trunc, info = env.step(np.array([0.5, 0, 0, 0, 0, 0, -1.0]))
        assert not term and not trunc and info["success"] is False and r == 0.0
        assert not np.array_equal(o2["state"], obs["state"])  # the arm moved
    finally:
        env.close()


def test_checker_passes_and_is_deterministic(spatial_env):
    checks = check_env(spatial_env, seed=3, init_state=5)
    assert all(c.ok for c in checks), [(c.name, c.detail) for c in checks if not c.ok]
    assert {c.name for c in checks} >= {"determinism", "truncation", "nan_action"}


def test_init_states_differ_and_images_upright(spatial_env):
    a, _ = spatial_env.reset(seed=0, options={"init_state": 0})
    b, _ = spatial_env.reset(seed=0, options={"init_state": 1})
    assert not np.array_equal(a["images"]["agentview"], b["images"]["agentview"])
    # robosuite renders upside down; deva-bench returns raw[::-1, ::-1] (as openpi / OpenVLA do)
    raw = spatial_env.unwrapped.sim.env._get_observations(force_update=True)
    obs = spatial_env.unwrapped._observation(raw)
    for cam in ("agentview", "robot0_eye_in_hand"):
        assert np.array_equal(obs["images"][cam], raw[f"{cam}_image"][::-1, ::-1])
        assert obs["images"][cam].flags["C_CONTIGUOUS"]


def test_success_detected_when_goal_holds(spatial_env):
    """libero_spatial task 0: put the black bowl on the plate in the sim state → terminated, success."""
    env = spatial_env
    env.reset(seed=0, options={"init_state": 0})
    rs = env.unwrapped.sim.env
    sim = rs.sim
    bowl, plate = rs.objects_dict["akita_black_bowl_1"], rs.objects_dict["plate_1"]
    assert not env.unwrapped.check_success()
    plate_pos = sim.data.body_xpos[sim.model.body_name2id(plate.root_body)].copy()
    qpos = sim.data.get_joint_qpos(bowl.joints[-1]).copy()
    qpos[:3] = plate_pos + np.array([0.0, 0.0, 0.03])
    sim.data.set_joint_qpos(bowl.joints[-1], qpos)
    sim.forward()
    for _ in range(4):
        _, reward, term, trunc, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        if term:
            break
    assert term and info["success"] and reward == 1.0 and not trunc
    assert info["episode_metrics"]["goal_credit"] == 1.0


def test_bad_task_and_init_state(spatial_env):
    with pytest.raises(UsageError, match="valid 0..9"):
        deva_bench.make("libero_spatial", 12)
    with pytest.raises(UsageError, match="has 50"):
        spatial_env.reset(seed=0, options={"init_state": 50})


def test_goal_credit_counts_predicates_at_the_best_moment():
    """libero_10 task 0 has two goals (soup in basket, sauce in basket): one placed → 0.5, not success."""
    env = deva_bench.make("libero_10", 0, resolution=(64, 64))
    try:
        env.reset(seed=0, options={"init_state": 0})
        rs = env.unwrapped.sim.env
        sim = rs.sim
        assert env.unwrapped.goal_fraction() == 0.0
        soup, basket = rs.objects_dict["alphabet_soup_1"], rs.objects_dict["basket_1"]
        q = sim.data.get_joint_qpos(soup.joints[-1]).copy()
        q[:3] = sim.data.body_xpos[sim.model.body_name2id(basket.root_body)] + np.array([0, 0, 0.06])
        sim.data.set_joint_qpos(soup.joints[-1], q)
        sim.forward()
        for _ in range(10):
            _, _, term, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        assert not term and info["episode_metrics"]["goal_credit"] == 0.5
        q[:3] = [0.0, 0.0, 1.5]  # take it out again: the best moment is kept
        sim.data.set_joint_qpos(soup.joints[-1], q)
        sim.forward()
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        assert env.unwrapped.goal_fraction() == 0.0 and info["episode_metrics"]["goal_credit"] == 0.5
    finally:
        env.close()


def test_bit_identical_to_a_raw_hf_libero_loop():
    """LiberoEnv against the loop openpi / OpenVLA write by hand on hf-libero (OffScreenRenderEnv, seed,
    reset, set_init_state, 10 settle steps rendered every step, then the actions): every image,
    the proprio state, reward and done are bit-identical, though LiberoEnv skips settle renders."""
    import robosuite.utils.transform_utils as T

    from deva_bench.envs.libero.loader import import_libero, load_init_states, task_files

    proto = deva_bench.load_suite("libero_spatial")
    files = task_files(proto.name, proto.tasks[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 7))
    cams = list(proto.cameras)

    def frame(raw):
        images = {c: np.ascontiguousarray(raw[f"{c}_image"][::-1, ::-1]) for c in cams}
        state = np.concatenate([raw["robot0_eef_pos"], T.quat2axisangle(raw["robot0_eef_quat"].copy()),
                                raw["robot0_gripper_qpos"]])
        return images, state

    sim = import_libero().OffScreenRenderEnv(bddl_file_name=str(files.bddl), camera_heights=128, camera_widths=128,
                                             camera_names=cams, control_freq=20, controller="OSC_POSE", hard_reset=True)
    try:
        sim.seed(5)
        sim.reset()
        raw = sim.set_init_state(load_init_states(str(files.init_states))[3])
        for _ in range(10):
            raw, _, _, _ = sim.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        ref = [(*frame(raw), None, None)]
        for a in actions:
            raw, r, done, _ = sim.step(a.copy())
            ref.append((*frame(raw), float(r), bool(done)))
    finally:
        sim.close()
    env = deva_bench.make("libero_spatial", 0, resolution=(128, 128))
    try:
        obs, _ = env.reset(seed=5, options={"init_state": 3})
        got = [(obs["images"], obs["state"], None, None)]
        for a in actions:
            obs, r, term, _, _ = env.step(a)
            got.append((obs["images"], obs["state"], r, term))
    finally:
        env.close()
    for i, ((img_a, st_a, r_a, d_a), (img_b, st_b, r_b, d_b)) in enumerate(zip(ref, got)):
        assert all(np.array_equal(img_a[c], img_b[c]) for c in cams), f"images differ at step {i}"
        assert np.array_equal(st_a, st_b), f"state differs at step {i}: {st_a} vs {st_b}"
        assert (r_a, d_a) == (r_b, d_b), i


def test_render_next_false_skips_camera_renders_and_nothing_else():
    """A chunked policy (execute 5) reads every 5th observation: with ``render_next`` False on the
    other steps their observations carry no images, and the ones read are bit-identical to the
    render-every-step path, as are every state, reward, flag and info."""
    import time

    env = deva_bench.make("libero_spatial", 0, resolution=(128, 128))
    u = env.unwrapped
    actions = np.random.default_rng(1).uniform(-1, 1, (15, 7))

    def rollout(lazy):
        obs, _ = env.reset(seed=2, options={"init_state": 4})
        out, t0 = [(obs, None)], time.perf_counter()
        for i, a in enumerate(actions):
            if lazy:
                u.render_next = (i + 1) % 5 == 0
            obs, r, term, trunc, info = env.step(a)
            out.append((obs, (r, term, trunc, info)))
        return out, time.perf_counter() - t0

    try:
        (full, t_full), (lazy, t_lazy) = rollout(False), rollout(True)
    finally:
        env.close()
    print(f"15 steps: every step rendered {t_full:.2f} s, every 5th {t_lazy:.2f} s")
    for i, ((a, ra), (b, rb)) in enumerate(zip(full, lazy)):
        assert np.array_equal(a["state"], b["state"]) and ra == rb, i
        if i % 5 == 0:
            assert all(np.array_equal(a["images"][c], b["images"][c]) for c in u.cameras), f"images differ at {i}"
        else:
            assert "images" not in b, i
