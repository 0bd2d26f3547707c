"""The env checker shipped with deva-bench: spaces, determinism, info keys, caps, bad actions.

Works on any deva-bench suite env (a :class:`~deva_bench.envs.base.SuiteEnv`, or its proxy in a
``--sim-python`` worker). ``check_env`` returns one ``Check`` per property so a CLI or a test can
show exactly which contract broke.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from deva_bench.envs.keys import SUCCESS


@dataclass
class Check:
    name: str
    ok: bool
    detail: str = ""


def _same_obs(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_obs(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    return a == b


def _run(checks: list[Check], name: str, fn: Callable[[], str | None]) -> None:
    try:
        detail = fn()
        checks.append(Check(name, True, detail or ""))
    except AssertionError as e:
        checks.append(Check(name, False, str(e)))
    except Exception as e:  # noqa: BLE001 - a crash is a failed check, reported with its reason
        checks.append(Check(name, False, f"{type(e).__name__}: {e}"))


def check_env(env, seed: int = 0, init_state: int | None = 0, steps: int = 3) -> list[Check]:
    """Check one env (created with a small ``max_steps`` for the truncation check to be quick)."""
    checks: list[Check] = []
    u = env.unwrapped
    opts = {"init_state": init_state} if init_state is not None else {}
    state: dict[str, Any] = {}

    def spaces_ok():
        osp, asp = env.observation_space, env.action_space
        assert isinstance(osp, spaces.Dict), f"observation space is {type(osp).__name__}, expected Dict"
        for k in ("images", "state", "instruction"):
            assert k in osp.spaces, f"observation space lacks {k!r}"
        for cam, box in osp["images"].spaces.items():
            assert box.dtype == np.uint8 and len(box.shape) == 3 and box.shape[2] == 3, f"camera {cam}: {box}"
        assert isinstance(asp, spaces.Box) and asp.shape == (getattr(u, "protocol").action_dim,), f"action space {asp}"
        assert np.all(asp.low == -1) and np.all(asp.high == 1), "action space must be Box(-1, 1)"
        return f"cameras {list(osp['images'].spaces)}, state {osp['state'].shape}, action {asp.shape}"

    def reset_ok():
        obs, info = env.reset(seed=seed, options=opts)
        state["obs"] = obs
        assert env.observation_space.contains(obs), "reset observation not in observation_space"
        assert SUCCESS in info, f"reset info lacks {SUCCESS!r}"
        return None

    def deterministic():
        obs2, _ = env.reset(seed=seed, options=opts)
        assert _same_obs(state["obs"], obs2), "same seed and init state gave a different first observation"
        return "same seed + init state -> bit-identical first observation"

    def step_ok():
        env.reset(seed=seed, options=opts)
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        for _ in range(steps):
            out = env.step(a)
            assert len(out) == 5, "step must return (obs, reward, terminated, truncated, info)"
            obs, r, term, trunc, info = out
            assert env.observation_space.contains(obs), "step observation not in observation_space"
            assert isinstance(term, (bool, np.bool_)) and isinstance(trunc, (bool, np.bool_)), "flags must be bool"
            assert SUCCESS in info and isinstance(info[SUCCESS], (bool, np.bool_)), f"info lacks bool {SUCCESS!r}"
            assert bool(term) == bool(info[SUCCESS]), f"terminated must equal {SUCCESS}"
        return f"{steps} steps"

    def record_ok():
        rec = u.protocol_record()
        assert isinstance(rec, dict) and isinstance(rec.get("max_steps"), int), "protocol_record() lacks int max_steps"
        state["cap"] = rec["max_steps"]
        cams = env.observation_space["images"].spaces
        assert sorted(rec.get("cameras") or []) == sorted(cams), "protocol_record() cameras differ from the observation space"
        return f"max_steps {rec['max_steps']}"

    def truncates():
        cap = int(state.get("cap") or u.protocol_record()["max_steps"])
        env.reset(seed=seed, options=opts)
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        trunc, n = False, 0
        while not trunc and n < cap + 1:
            _, _, term, trunc, _ = env.step(a)
            n += 1
            if term:
                return f"succeeded at step {n} before the cap"
        assert trunc and n == cap, f"expected truncation at step {cap}, got {'none' if not trunc else n}"
        return f"truncated at step {cap}"

    def rejects_nan():
        env.reset(seed=seed, options=opts)
        bad = np.full(env.action_space.shape, np.nan, dtype=np.float32)
        try:
            env.step(bad)
        except (ValueError, AssertionError):
            return "NaN action rejected"
        raise AssertionError("a NaN action was accepted")

    _run(checks, "spaces", spaces_ok)
    _run(checks, "protocol_record", record_ok)
    _run(checks, "reset", reset_ok)
    if checks[-1].ok:
        _run(checks, "determinism", deterministic)
    _run(checks, "step", step_ok)
    _run(checks, "truncation", truncates)
    _run(checks, "nan_action", rejects_nan)
    return checks
