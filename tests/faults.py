"""Fault injection for tests: env wrappers that make the simulator fail on purpose."""
import gymnasium as gym


class CrashAtStep(gym.Wrapper):
    """Raises inside step() at step 3 of episodes whose index is odd (a simulated sim crash)."""

    def reset(self, *, seed=None, options=None):
        self._n = 0
        self._crash = bool((options or {}).get("episode_key", {}).get("episode", 0) % 2)
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._n += 1
        if self._crash and self._n == 3:
            raise RuntimeError("injected simulator crash (MuJoCo instability)")
        return self.env.step(action)


def crash_odd_episodes(env, protocol):
    return CrashAtStep(env)


class NumpyInfoNanScore(gym.Wrapper):
    """Puts numpy scalars/arrays into ``episode_extra`` (reset) and ``episode_metrics`` (steps), and
    a NaN ``score`` at step 2 of episode 1 (an env with a scoring bug)."""

    def reset(self, *, seed=None, options=None):
        import numpy as np

        self._n = 0
        self._nan = (options or {}).get("episode_key", {}).get("episode", 0) == 1
        obs, info = self.env.reset(seed=seed, options=options)
        extra = {**info.get("episode_extra", {}), "np_float": np.float32(0.5), "np_int": np.int64(3),
                 "np_bool": np.bool_(True), "np_arr": np.arange(3), "nested": {"v": (np.float64(1.5),)}}
        return obs, {**info, "episode_extra": extra}

    def step(self, action):
        import numpy as np

        obs, reward, terminated, truncated, info = self.env.step(action)
        self._n += 1
        info = {**info, "episode_metrics": {"np_metric": np.float64(0.25) * self._n}}
        if self._nan and self._n == 2:
            info["score"] = float("nan")
        return obs, reward, terminated, truncated, info


def numpy_info_nan_score(env, protocol):
    return NumpyInfoNanScore(env)
