"""``wrap(env, protocol)``: every axis the suite supports, stacked; each acts only on episodes
whose variant names it (``"camera:3"``), the control ``""`` passes through untouched."""
from __future__ import annotations

import gymnasium as gym

from deva_bench.perturb.base import record
from deva_bench.perturb.support import supported_axes
from deva_bench.perturb.variants import parse_variant

AXIS_WRAPPERS = {
    "camera": "deva_bench.perturb.axes.camera:CameraPerturbation",
    "lighting": "deva_bench.perturb.axes.lighting:LightingPerturbation",
    "background": "deva_bench.perturb.axes.background:BackgroundPerturbation",
    "robot_init": "deva_bench.perturb.axes.robot_init:RobotInitPerturbation",
    "layout": "deva_bench.perturb.axes.layout:LayoutPerturbation",
    "noise": "deva_bench.perturb.axes.noise:NoisePerturbation",
    "language": "deva_bench.perturb.axes.language:LanguagePerturbation",
}
# Scene axes first (they re-render), then observation axes on top of the re-rendered view.
ORDER = ("robot_init", "layout", "camera", "lighting", "background", "noise", "language")


class VariantGate(gym.Wrapper):
    """Outermost layer: rejects variants no inner layer handles and marks the control."""

    def __init__(self, env: gym.Env, protocol, axes: tuple[str, ...]):
        super().__init__(env)
        self.protocol = protocol
        self.axes = axes

    def reset(self, *, seed=None, options=None):
        key = (options or {}).get("episode_key") or {}
        parsed = parse_variant(key.get("variant", "") or "")
        if parsed is not None and parsed[0] not in self.axes:
            from deva_bench.perturb.support import check_supported

            check_supported(self.protocol, [parsed[0]])
        from deva_bench.perturb.support import before_reset

        before_reset(self.env, self.protocol)
        obs, info = self.env.reset(seed=seed, options=options)
        if parsed is None and "episode_key" in (options or {}):
            record(info, None, 0, None)
        return obs, info


def _wrap(env: gym.Env, protocol, cameras: str) -> gym.Env:
    from deva_bench.registry import load_ref

    axes = supported_axes(protocol)
    for axis in ORDER:
        if axis in axes:
            env = load_ref(AXIS_WRAPPERS[axis])(env, protocol, cameras=cameras)
    return VariantGate(env, protocol, axes)


def wrap(env: gym.Env, protocol) -> gym.Env:
    """RunConfig env_wrapper: camera and noise act on third-person cameras only."""
    return _wrap(env, protocol, "third_person")


def wrap_all_cameras(env: gym.Env, protocol) -> gym.Env:
    """Like :func:`wrap`, but camera and noise also act on wrist cameras."""
    return _wrap(env, protocol, "all")
