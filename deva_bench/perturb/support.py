"""Which axes a suite can take, and the simulator hook ("scene") that scene axes act through."""
from __future__ import annotations

from deva_bench.errors import UsageError
from deva_bench.perturb.variants import AXES

# Observation-level axes work on any suite (they only touch the observation dict).
GENERIC_AXES = ("noise", "language")
# Axes that only change what a camera sees (dropped on camera-less suites).
IMAGE_AXES = ("noise", "camera", "lighting", "background")
# Scene axes need a hook for the suite's simulator: "module:Class" taking the unwrapped env.
SCENE_AXES = ("camera", "lighting", "robot_init", "layout", "background")
SCENE_HOOKS = {"libero": ("deva_bench.perturb.hooks.libero:LiberoScene", SCENE_AXES),
               "metaworld": ("deva_bench.perturb.hooks.metaworld:MetaWorldScene", SCENE_AXES),
               "yam": ("deva_bench.perturb.hooks.yam:YamScene", SCENE_AXES)}


def supported_axes(protocol) -> tuple[str, ...]:
    """Axes that ``protocol``'s simulator supports, in canonical order (image axes need a camera)."""
    scene = SCENE_HOOKS.get(protocol.simulator, ("", ()))[1]
    ok = tuple(a for a in AXES if a in GENERIC_AXES or a in scene)
    if not protocol.cameras:  # nothing would see an image axis
        ok = tuple(a for a in ok if a not in IMAGE_AXES)
    return ok


def check_supported(protocol, axes) -> None:
    """A clear error before anything runs when the suite cannot take one of ``axes``."""
    ok = supported_axes(protocol)
    bad = [a for a in axes if a not in ok]
    if bad:
        raise UsageError(f"suite {protocol.name} (simulator {protocol.simulator}) cannot perturb "
                         f"{', '.join(bad)}: supported axes there are {', '.join(ok)}")


def scene_for(env, protocol, axis: str):
    """The simulator hook of ``env`` for a scene axis (raises UsageError if there is none)."""
    from deva_bench.registry import load_ref

    check_supported(protocol, [axis])
    return load_ref(SCENE_HOOKS[protocol.simulator][0])(env.unwrapped, protocol)


def before_reset(env, protocol) -> None:
    """Before every reset of a perturbed run: simulators whose model survives a reset get the visual
    fields a previous episode's axis wrote restored (nothing is written when nothing changed)."""
    from deva_bench.registry import load_ref

    ref = SCENE_HOOKS.get(protocol.simulator)
    if ref is None or not any(a in supported_axes(protocol) for a in ref[1]):
        return
    cls = load_ref(ref[0])
    if cls.PERSISTENT_MODEL:
        cls(env.unwrapped, protocol).restore_pristine()
