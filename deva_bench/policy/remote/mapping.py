"""Observation mappings: deva-bench observations → the keys a remote server expects, and back.

A deva-bench observation is ``{"images": {camera: HxWx3 uint8}, "state": (n,), "instruction": str}``.
A mapping is declared as data (in a policy file's ``args.mapping``), one entry per wire key::

    mapping:
      observation/image: {from: images.agentview, resize_with_pad: [224, 224]}
      observation/wrist_image: {from: images.robot0_eye_in_hand, resize_with_pad: [224, 224]}
      observation/state: {from: state}
      prompt: instruction            # shorthand for {from: instruction}

``from`` is a dotted path into the observation; optional ``resize_with_pad: [H, W]`` (images) and
``dtype`` (e.g. float32). The mapping ``"deva"`` (the default) sends the observation unchanged.
The server uses the same mapping backwards (wire key → path), without the resizing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from deva_bench.errors import UsageError
from deva_bench.policy.remote.errors import RemotePolicyError
from deva_bench.policy.remote.image import jpeg_lanczos_resize, resize_with_pad

PASSTHROUGH = "deva"
FIELD_OPTIONS = ("from", "resize_with_pad", "dtype")


@dataclass(frozen=True)
class Field:
    key: str
    source: tuple[str, ...]
    resize: tuple[int, int] | None = None
    dtype: str | None = None


def _parse_field(key: str, decl: Any) -> Field:
    if isinstance(decl, str):
        decl = {"from": decl}
    if not isinstance(decl, dict) or "from" not in decl:
        raise UsageError(f"mapping entry {key!r}: expected a path string or {{from: PATH, ...}}")
    unknown = sorted(set(decl) - set(FIELD_OPTIONS))
    if unknown:
        raise UsageError(f"mapping entry {key!r}: unknown option(s) {unknown}; valid: {', '.join(FIELD_OPTIONS)}")
    resize = decl.get("resize_with_pad")
    if resize is not None:
        if not (isinstance(resize, (list, tuple)) and len(resize) == 2 and all(isinstance(v, int) and v > 0 for v in resize)):
            raise UsageError(f"mapping entry {key!r}: resize_with_pad must be [height, width], got {resize!r}")
        resize = (int(resize[0]), int(resize[1]))
    dtype = decl.get("dtype")
    if dtype is not None:
        try:
            np.dtype(dtype)
        except TypeError:
            raise UsageError(f"mapping entry {key!r}: unknown dtype {dtype!r}") from None
    return Field(key=str(key), source=tuple(str(decl["from"]).split(".")), resize=resize, dtype=dtype)


class ObservationMapping:
    """Turns deva-bench observations into wire dicts (``encode``) and wire dicts back (``decode``)."""

    def __init__(self, fields: tuple[Field, ...] = (), name: str = PASSTHROUGH):
        self.fields = fields
        self.name = name

    @classmethod
    def from_decl(cls, decl: Any, name: str = "") -> "ObservationMapping":
        """``None`` / ``"deva"``: pass-through; a dict: one entry per wire key (see module doc)."""
        if decl is None or decl == PASSTHROUGH:
            return cls()
        if not isinstance(decl, dict) or not decl:
            raise UsageError(f"bad observation mapping {decl!r}: expected '{PASSTHROUGH}' or a dict of wire keys")
        return cls(tuple(_parse_field(k, v) for k, v in decl.items()), name=name or "custom")

    @property
    def passthrough(self) -> bool:
        return not self.fields

    def cameras(self) -> tuple[str, ...]:
        """Cameras the mapping reads (``images.<camera>`` sources)."""
        return tuple(f.source[1] for f in self.fields if len(f.source) == 2 and f.source[0] == "images")

    def encode(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        """deva-bench observation → wire dict (resizing images where declared)."""
        if self.passthrough:
            return dict(obs)
        out: dict[str, Any] = {}
        for f in self.fields:
            value: Any = obs
            for i, part in enumerate(f.source):
                if not isinstance(value, Mapping) or part not in value:
                    have = sorted(value) if isinstance(value, Mapping) else type(value).__name__
                    raise RemotePolicyError(f"mapping {self.name!r}: observation has no "
                                            f"{'.'.join(f.source[:i + 1])!r} for {f.key!r} (has {have})")
                value = value[part]
            if f.resize is not None:
                value = resize_with_pad(np.asarray(value), *f.resize)
            if f.dtype is not None:
                value = np.asarray(value, dtype=f.dtype)
            out[f.key] = value
        return out

    def decode(self, wire: Mapping[str, Any]) -> dict[str, Any]:
        """Wire dict → deva-bench observation (the server side; keys not in the mapping are kept)."""
        if self.passthrough:
            return dict(wire)
        out: dict[str, Any] = {k: v for k, v in wire.items() if k not in {f.key for f in self.fields}}
        for f in self.fields:
            if f.key not in wire:
                raise RemotePolicyError(f"observation lacks {f.key!r} (mapping {self.name!r} needs "
                                        f"{', '.join(x.key for x in self.fields)})")
            node = out
            for part in f.source[:-1]:
                node = node.setdefault(part, {})
            node[f.source[-1]] = wire[f.key]
        return out

    def to_dict(self) -> dict[str, Any]:
        """The mapping as data (recorded in the run manifest)."""
        if self.passthrough:
            return {"name": PASSTHROUGH}
        return {"name": self.name, "fields": {f.key: {"from": ".".join(f.source), "resize_with_pad": f.resize,
                                                     "dtype": f.dtype} for f in self.fields}}


def resolve_mapping(value: Any) -> ObservationMapping:
    """A mapping from a declaration: ``"deva"``/None, an inline dict, or the name of a policy whose
    file declares ``args.mapping`` (e.g. ``openpi_libero``)."""
    if value is None or value == PASSTHROUGH or isinstance(value, dict):
        return ObservationMapping.from_decl(value)
    if not isinstance(value, str):
        raise UsageError(f"bad observation mapping {value!r}")
    from deva_bench.errors import suggest
    from deva_bench.policy.registry import load_declarations

    decls = {n: d for n, d in load_declarations().items() if isinstance(d.args.get("mapping"), dict)}
    if value not in decls:
        valid = ", ".join([PASSTHROUGH, *sorted(decls)])
        raise UsageError(f"unknown observation mapping {value!r}.{suggest(value, decls)} Valid: {valid}")
    return ObservationMapping.from_decl(decls[value].args["mapping"], name=value)


# -- family mappings: a model family's own client conventions, as code ---------------------------
# ObservationMapping above renames keys (openpi). OpenVLA-OFT and GR00T clients also reshape the
# observation and post-process the actions; their mappings are named here and chosen by a policy
# file's ``args.mapping`` (policies/oft_libero.yaml, policies/gr00t_libero.yaml). Each declares the
# spec it needs (cameras, state and action sizes), which ``run`` checks against the suite first.

LIBERO_CAMERAS = ("agentview", "robot0_eye_in_hand")


def rlds_gripper_to_libero(actions: np.ndarray) -> np.ndarray:
    """Gripper (last column) from the RLDS convention (0 = close, 1 = open) to LIBERO's
    (-1 = open, +1 = close): ``2g - 1``, binarised with ``np.sign``, then sign-inverted.
    OpenVLA-OFT: experiments/robot/robot_utils.py ``normalize_gripper_action(binarize=True)`` then
    ``invert_gripper_action``, applied per action by run_libero_eval.py ``process_action``.
    GR00T: gr00t/eval/sim/LIBERO/libero_env.py ``LiberoEnv.step`` (the same two functions)."""
    out = np.array(actions, dtype=np.float64)
    out[..., -1] = -np.sign(2.0 * out[..., -1] - 1.0)
    return out.astype(np.float32)


def _get(obs: Mapping[str, Any], path: str, mapping: str) -> Any:
    value: Any = obs
    for part in path.split("."):
        if not isinstance(value, Mapping) or part not in value:
            have = sorted(value) if isinstance(value, Mapping) else type(value).__name__
            raise RemotePolicyError(f"mapping {mapping!r}: observation has no {path!r} (has {have})")
        value = value[part]
    return value


def _state(obs: Mapping[str, Any], dim: int, mapping: str) -> np.ndarray:
    s = np.asarray(_get(obs, "state", mapping), dtype=np.float64)
    if s.shape != (dim,):
        raise RemotePolicyError(f"mapping {mapping!r}: state of shape {s.shape}, expected ({dim},)")
    return s


def _chunk(actions: Any, action_dim: int, where: str) -> np.ndarray:
    """A reply's actions as a finite ``(T, action_dim)`` array, or RemotePolicyError saying why not."""
    try:
        a = np.asarray(actions)
    except (TypeError, ValueError) as e:
        raise RemotePolicyError(f"{where}: actions are not an array ({e})") from None
    if a.dtype.kind not in "iuf":
        raise RemotePolicyError(f"{where}: actions must be numeric, got dtype {a.dtype}")
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] != action_dim:
        raise RemotePolicyError(f"{where}: actions of shape {a.shape}, expected (T, {action_dim})")
    if not np.all(np.isfinite(a)):
        raise RemotePolicyError(f"{where}: actions contain NaN or inf")
    return a


class OftLiberoMapping:
    """OpenVLA-OFT's LIBERO client (moojink/openvla-oft, experiments/robot/libero/run_libero_eval.py).

    Request (vla-scripts/deploy.py ``get_server_action`` reads ``instruction`` and passes the payload
    to openvla_utils.py ``get_vla_action``, which reads ``full_image``, every key containing
    ``wrist``, and ``state``):
    - ``full_image`` / ``wrist_image``: agentview / wrist camera, 180° rotated (libero_utils.py
      ``get_libero_image`` / ``get_libero_wrist_image``: ``img[::-1, ::-1]``; the LIBERO suite's
      ``image_orientation: openpi`` gives exactly that), then JPEG round trip + Lanczos resize to
      224 (run_libero_eval.py ``prepare_observation`` -> openvla_utils.py ``resize_image_for_policy``;
      size from robot_utils.py ``get_image_resize_size``: 224). The 90% center crop is NOT the
      client's: the server does it (deploy.py ``center_crop=True`` -> ``prepare_images_for_vla``).
    - ``state``: eef pos (3) + axis-angle (3, robosuite's quat2axisangle) + gripper qpos (2), float64
      (``prepare_observation``; the suite's ``state_layout`` / ``quat_convention: robosuite``).
    - ``instruction``: the benchmark's task language (``task.language``).
    Reply: the chunk as a list of NUM_ACTIONS_CHUNK (8) actions of 7 (``get_vla_action`` returns
    ``[action[i] for i ...]``); the gripper is turned into LIBERO's (:func:`rlds_gripper_to_libero`).
    The chunk of 8 executed open loop (``num_open_loop_steps = 8``) is the policy file's ``chunk``.
    """

    name = "oft_libero"
    action_dim = 7
    state_dim = 8
    image_size = (224, 224)

    def cameras(self) -> tuple[str, ...]:
        return LIBERO_CAMERAS

    def encode(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        h, w = self.image_size
        img = jpeg_lanczos_resize(np.asarray(_get(obs, "images.agentview", self.name)), h, w)
        wrist = jpeg_lanczos_resize(np.asarray(_get(obs, "images.robot0_eye_in_hand", self.name)), h, w)
        return {"full_image": img, "wrist_image": wrist, "state": _state(obs, self.state_dim, self.name),
                "instruction": str(_get(obs, "instruction", self.name))}

    def actions(self, reply: Any, where: str) -> np.ndarray:
        if isinstance(reply, list) and reply and all(isinstance(a, np.ndarray) for a in reply):
            if len({a.shape for a in reply}) != 1:
                raise RemotePolicyError(f"{where}: actions of different shapes {[a.shape for a in reply]}")
            reply = np.stack(reply)
        if not isinstance(reply, np.ndarray):
            shown = reply if isinstance(reply, str) else type(reply).__name__
            raise RemotePolicyError(f"{where}: expected a list of actions, got {str(shown)[:200]!r}")
        return rlds_gripper_to_libero(_chunk(reply, self.action_dim, where))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "cameras": list(self.cameras()), "image_size": list(self.image_size),
                "image_preprocessing": "[::-1, ::-1] (suite), JPEG q95 round trip, Lanczos resize (PIL)",
                "state_dim": self.state_dim, "gripper": "rlds -> libero (sign(2g-1), inverted)"}


class Gr00tLiberoMapping:
    """GR00T N1.6's LIBERO client (NVIDIA/Isaac-GR00T; embodiment ``LIBERO_PANDA``).

    Keys and conventions from gr00t/eval/sim/LIBERO/libero_env.py ``LiberoEnv._process_observation``
    and gr00t/configs/data/embodiment_configs.py ``"libero_panda"``: cameras ``image`` (agentview)
    and ``wrist_image``, both ``[::-1, ::-1]`` at the 256x256 render size (no resize on the client);
    state keys ``x y z roll pitch yaw`` (1 each: eef pos + robosuite axis-angle) and ``gripper`` (2,
    qpos); language key ``annotation.human.action.task_description``; action keys
    ``x y z roll pitch yaw gripper`` (1 each), horizon 16 (``delta_indices`` 0..15), gripper turned
    into LIBERO's by ``LiberoEnv.step`` (:func:`rlds_gripper_to_libero`). Arrays are batched
    ``(B, T, ...)`` with T = 1 (``delta_indices=[0]``): video uint8, state float32.

    ``layout``: ``flat`` — what ``run_gr00t_server.py --use-sim-policy-wrapper`` (the LIBERO README's
    command) expects: ``video.image``, ``state.x``, ... and the language key with a list of B
    strings; replies ``action.x``, ... (gr00t/policy/gr00t_policy.py ``Gr00tSimPolicyWrapper``).
    ``nested`` — ``Gr00tPolicy`` served directly: ``{"video": {cam}, "state": {name},
    "language": {key: [[str]] * B}}``; replies ``{"x": (B, T, 1), ...}``.
    """

    name = "gr00t_libero"
    action_dim = 7
    state_dim = 8
    image_size = None
    VIDEO = {"image": "agentview", "wrist_image": "robot0_eye_in_hand"}
    STATE = {"x": (0, 1), "y": (1, 2), "z": (2, 3), "roll": (3, 4), "pitch": (4, 5), "yaw": (5, 6), "gripper": (6, 8)}
    ACTIONS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
    LANGUAGE = "annotation.human.action.task_description"
    LAYOUTS = ("flat", "nested")

    def __init__(self, layout: str = "flat"):
        if layout not in self.LAYOUTS:
            raise UsageError(f"mapping gr00t_libero: layout must be one of {', '.join(self.LAYOUTS)}, got {layout!r}")
        self.layout = layout

    def cameras(self) -> tuple[str, ...]:
        return tuple(self.VIDEO.values())

    def modality_keys(self) -> dict[str, list[str]]:
        """What the server's ``get_modality_config`` must list, per modality."""
        return {"video": list(self.VIDEO), "state": list(self.STATE), "action": list(self.ACTIONS),
                "language": [self.LANGUAGE]}

    def encode_batch(self, observations: list[Mapping[str, Any]]) -> dict[str, Any]:
        """B observations -> one batched GR00T observation (B = len(observations), T = 1)."""
        video = {k: np.stack([np.asarray(_get(o, f"images.{cam}", self.name), dtype=np.uint8)
                              for o in observations])[:, None] for k, cam in self.VIDEO.items()}
        states = np.stack([_state(o, self.state_dim, self.name) for o in observations]).astype(np.float32)
        state = {k: np.ascontiguousarray(states[:, None, a:b]) for k, (a, b) in self.STATE.items()}
        texts = [str(_get(o, "instruction", self.name)) for o in observations]
        if self.layout == "nested":
            return {"video": video, "state": state, "language": {self.LANGUAGE: [[t] for t in texts]}}
        return {**{f"video.{k}": v for k, v in video.items()}, **{f"state.{k}": v for k, v in state.items()},
                self.LANGUAGE: texts}

    def actions_batch(self, reply: Any, batch: int, where: str) -> list[np.ndarray]:
        """The action dict of a ``get_action`` reply -> B chunks ``(T, 7)`` in LIBERO's convention."""
        if not isinstance(reply, dict):
            raise RemotePolicyError(f"{where}: expected a dict of actions, got {type(reply).__name__}")
        prefix = "action." if self.layout == "flat" else ""
        parts = []
        for k in self.ACTIONS:
            a = reply.get(prefix + k)
            if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf":
                raise RemotePolicyError(f"{where}: no numeric array {prefix + k!r} in the reply "
                                        f"(has {sorted(map(str, reply))})")
            if a.ndim != 3 or a.shape[0] != batch or a.shape[2] != 1:
                raise RemotePolicyError(f"{where}: {prefix + k!r} of shape {a.shape}, expected ({batch}, T, 1)")
            parts.append(a)
        if len({p.shape[1] for p in parts}) != 1:
            raise RemotePolicyError(f"{where}: action keys have different horizons {[p.shape[1] for p in parts]}")
        full = np.concatenate(parts, axis=2)
        return [rlds_gripper_to_libero(_chunk(full[i], self.action_dim, where)) for i in range(batch)]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "layout": self.layout, "cameras": self.VIDEO, "state": self.STATE,
                "actions": list(self.ACTIONS), "language": self.LANGUAGE,
                "gripper": "rlds -> libero (sign(2g-1), inverted)"}


FAMILY_MAPPINGS = {"oft_libero": OftLiberoMapping, "gr00t_libero": Gr00tLiberoMapping}


def family_mapping(name: Any, family: str, **options: Any):
    """The family mapping ``name`` (one of FAMILY_MAPPINGS made for ``family``); UsageError otherwise."""
    valid = sorted(n for n in FAMILY_MAPPINGS if n.startswith(family))
    if name not in valid:
        raise UsageError(f"unknown {family} mapping {name!r}; valid: {', '.join(valid)}")
    return FAMILY_MAPPINGS[name](**options)
