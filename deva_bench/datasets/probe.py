"""Per-step guidance measurements read from a suite's MuJoCo simulator, for ``deva-bench record``.

:func:`wrap` (a registered env wrapper, runner/wrappers.py) adds ``obs["guidance"]`` to every
observation, computed in the env's own process (any backend):

- ``contacts`` float32 (G, K, 3): world positions of each gripper's contacts with geoms that are
  not the robot's (NaN rows pad to K = ``MAX_CONTACTS``); G = number of grippers
- ``eef``      float32 (G, 3): each end effector's world position
- ``camera``   {camera: float64 (3, 4)}: world -> pixel of the image the policy sees (intrinsics
  from the camera's fovy, extrinsics from ``data.cam_xpos/cam_xmat``, the env's flips folded in)
- ``depth``    {camera: float32 (H, W)}: metres along the view axis, NaN where nothing is seen,
  in the same orientation as the RGB image

The simulator is read through ``env.unwrapped`` by a small adapter per simulator (robosuite for
LIBERO, LIBERO-Plus and yam; Meta-World's own MuJoCo model and data); each adapter declares how its
env orients images relative to the upright camera image (tests check it pixel for pixel).
:func:`deva_bench.datasets.guidance.episode_targets` turns an episode of these into targets.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from deva_bench.datasets.guidance import camera_matrix
from deva_bench.errors import UsageError

MAX_CONTACTS = 32
CONTACT_TOLERANCE = 1e-3   # metres: contacts with a larger signed distance are not touching
FAR_FRACTION = 0.99        # depth at >= 99% of the far plane = the pixel sees nothing


def depth_metres(buffer: np.ndarray, model) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> metres along the view axis (MuJoCo's znear/zfar, which are
    fractions of the model's extent); NaN at the far plane (nothing seen)."""
    extent = model.stat.extent
    near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
    d = near / (1.0 - np.asarray(buffer, dtype=np.float64) * (1.0 - near / far))
    return np.where(d >= FAR_FRACTION * far, np.nan, d).astype(np.float32)


def subtree_geoms(model, root_body: int) -> np.ndarray:
    """Geom ids of the bodies in the subtree of ``root_body``."""
    body = np.arange(model.nbody)
    inside = body == root_body
    for b in range(model.nbody):        # parents precede children in MuJoCo's body order
        if model.body_parentid[b] != b and inside[model.body_parentid[b]]:
            inside[b] = True
    return np.flatnonzero(inside[model.geom_bodyid])


class MujocoScene:
    """What guidance needs from one simulator. Subclasses give the raw model/data, the grippers'
    root bodies, the end-effector positions, a depth render, and the image orientation."""

    def __init__(self, env):
        self.env = env

    # the simulator (re-read each call: hard resets rebuild the model)
    def model_data(self):
        raise NotImplementedError

    def gripper_roots(self) -> list[int]:
        raise NotImplementedError

    def eef(self) -> np.ndarray:
        raise NotImplementedError

    def render_depth(self, camera: str, height: int, width: int) -> np.ndarray:
        """Metres, upright camera image (row 0 = top), NaN where nothing is seen."""
        raise NotImplementedError

    def flips(self, camera: str) -> tuple[bool, bool]:
        """(flip rows, mirror columns) of the env's image relative to the upright camera image."""
        raise NotImplementedError

    # -- shared ----------------------------------------------------------------------------------
    def orient(self, camera: str, a: np.ndarray) -> np.ndarray:
        rows, cols = self.flips(camera)
        a = a[::-1] if rows else a
        return np.ascontiguousarray(a[:, ::-1] if cols else a)

    def contacts(self) -> np.ndarray:
        """(G, MAX_CONTACTS, 3) contact positions of each gripper with non-robot geoms, NaN-padded."""
        model, data = self.model_data()
        roots = self.gripper_roots()
        grippers = [set(subtree_geoms(model, r).tolist()) for r in roots]
        robot = set().union(*(subtree_geoms(model, int(model.body_rootid[r])).tolist() for r in roots))
        out = np.full((len(roots), MAX_CONTACTS, 3), np.nan, dtype=np.float32)
        count = [0] * len(roots)
        for i in range(data.ncon):
            con = data.contact[i]
            if con.dist > CONTACT_TOLERANCE:
                continue
            g1, g2 = int(con.geom1), int(con.geom2)
            for j, geoms in enumerate(grippers):
                other = g2 if g1 in geoms else g1 if g2 in geoms else None
                if other is not None and other not in robot and count[j] < MAX_CONTACTS:
                    out[j, count[j]] = con.pos
                    count[j] += 1
        return out

    def projection(self, camera: str, height: int, width: int) -> np.ndarray:
        import mujoco

        model, data = self.model_data()
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            raise UsageError(f"guidance: no camera {camera!r} in the model")
        if np.any(model.cam_sensorsize[cid] > 0):
            raise UsageError(f"guidance: camera {camera!r} uses sensor-size intrinsics (not supported)")
        return camera_matrix(float(model.cam_fovy[cid]), data.cam_xpos[cid], data.cam_xmat[cid], height, width,
                             *self.flips(camera))

    def measure(self, shapes: dict[str, tuple[int, int]]) -> dict[str, Any]:
        """This step's measurements (module docstring) for cameras of the given (H, W)."""
        return {"contacts": self.contacts(), "eef": np.asarray(self.eef(), dtype=np.float32).reshape(-1, 3),
                "camera": {c: self.projection(c, *hw) for c, hw in shapes.items()},
                "depth": {c: self.orient(c, self.render_depth(c, *hw)) for c, hw in shapes.items()}}

    def close(self) -> None:
        pass


class RobosuiteScene(MujocoScene):
    """A robosuite env (LIBERO's ``env.sim.env``, yam's ``env.scene``): its robots' grippers and
    eef sites; depth from robosuite's own render context (bottom-up buffer)."""

    def __init__(self, env, rs_env, flip_cols: bool):
        super().__init__(env)
        self._rs, self._flip_cols = rs_env, flip_cols

    @property
    def rs(self):
        return self._rs() if callable(self._rs) else self._rs

    def model_data(self):
        sim = self.rs.sim
        return sim.model._model, sim.data._data

    def gripper_roots(self) -> list[int]:
        model, _ = self.model_data()
        import mujoco

        return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, r.gripper.root_body) for r in self.rs.robots]

    def eef(self) -> np.ndarray:
        _, data = self.model_data()
        return np.array([data.site_xpos[r.eef_site_id] for r in self.rs.robots])

    def render_raw(self, camera: str, height: int, width: int):
        """robosuite's (rgb, depth buffer) of ``camera``, bottom-up as robosuite returns them; shadows
        and reflections off for this render (depth does not change; a third of the cost on CPU GL)."""
        import mujoco

        sim = self.rs.sim
        flags = sim._render_context_offscreen.scn.flags
        keep = [(f, flags[f]) for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION)]
        try:
            for f, _ in keep:
                flags[f] = 0
            return sim.render(camera_name=camera, width=width, height=height, depth=True)
        finally:
            for f, v in keep:
                flags[f] = v

    def render_depth(self, camera, height, width):
        model, _ = self.model_data()
        return depth_metres(self.render_raw(camera, height, width)[1], model)[::-1]

    def flips(self, camera):
        return False, self._flip_cols


class MetaWorldScene(MujocoScene):
    """A Meta-World env (``env.sim``: SawyerXYZEnv): gripper = the ``hand`` body's subtree, end
    effector = ``tcp_center``; depth from a ``mujoco.Renderer`` of its own (metric output)."""

    def __init__(self, env):
        super().__init__(env)
        self._renderers: dict[tuple[int, int], Any] = {}

    def model_data(self):
        return self.env.sim.model, self.env.sim.data

    def gripper_roots(self):
        model, _ = self.model_data()
        return [model.body("hand").id]

    def eef(self):
        return np.array([self.env.sim.tcp_center])

    def renderer(self, height: int, width: int, depth: bool = True):
        import mujoco

        model, _ = self.model_data()
        key = (height, width, depth)
        if key not in self._renderers:
            model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
            model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
            r = mujoco.Renderer(model, height, width)
            if depth:
                r.enable_depth_rendering()
            self._renderers[key] = r
        return self._renderers[key]

    def render_depth(self, camera, height, width):
        model, data = self.model_data()
        r = self.renderer(height, width)
        r.update_scene(data, camera=camera)
        d = np.asarray(r.render(), dtype=np.float32)   # mujoco.Renderer: metres, upright
        far = model.vis.map.zfar * model.stat.extent
        return np.where(d >= FAR_FRACTION * far, np.nan, d).astype(np.float32)

    def flips(self, camera):
        from deva_bench.envs.metaworld.render import upside_down

        return (True, True) if upside_down(camera) else (False, False)

    def close(self):
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


def _libero(env) -> MujocoScene:
    orientation = str(env.protocol.options.get("image_orientation", "openpi"))
    return RobosuiteScene(env, lambda: env.sim.env, flip_cols=orientation == "openpi")


SCENES = {"libero": _libero, "libero_plus": _libero,
          "yam": lambda env: RobosuiteScene(env, lambda: env.scene, flip_cols=True),
          "metaworld": MetaWorldScene}


def check_supported(protocols, sim_python: str | None = None) -> None:
    """UsageError (before anything is written) if guidance cannot be measured for these suites."""
    bad = sorted({p.simulator for p in protocols if p.simulator not in SCENES})
    if bad or sim_python:
        why = f"no MuJoCo adapter for simulator(s) {', '.join(bad)}" if bad else "--sim-python envs are out of reach"
        raise UsageError(f"guidance targets: {why} (adapters: {', '.join(SCENES)}); record with --no-guidance")


def scene_for(env) -> MujocoScene:
    """The adapter for ``env`` (any wrapper around a deva-bench env); UsageError if its simulator
    has none."""
    u = getattr(env, "unwrapped", env)
    sim = getattr(u, "SIMULATOR", None)
    if sim not in SCENES:
        raise UsageError(f"guidance targets: no MuJoCo adapter for simulator {sim!r} (have: {', '.join(SCENES)}; "
                         "an env behind --sim-python is out of reach); record with --no-guidance")
    return SCENES[sim](u)


class GuidanceWrapper(gym.Wrapper):
    """Adds ``obs["guidance"]`` (module docstring) to every observation of an env with cameras."""

    def __init__(self, env):
        super().__init__(env)
        self.scene = scene_for(env)
        u = env.unwrapped
        self.shapes = {c: (int(u.height), int(u.width)) for c in getattr(u, "cameras", ())}
        self.observation_space = self._space(env.observation_space)

    def _space(self, base):
        if not isinstance(base, spaces.Dict):
            return base
        g = len(self.scene.rs.robots) if isinstance(self.scene, RobosuiteScene) else 1
        inf = np.inf
        guidance = spaces.Dict({
            "contacts": spaces.Box(-inf, inf, (g, MAX_CONTACTS, 3), np.float32),
            "eef": spaces.Box(-inf, inf, (g, 3), np.float32),
            "camera": spaces.Dict({c: spaces.Box(-inf, inf, (3, 4), np.float64) for c in self.shapes}),
            "depth": spaces.Dict({c: spaces.Box(0, inf, hw, np.float32) for c, hw in self.shapes.items()})})
        return spaces.Dict({**base.spaces, "guidance": guidance})

    def _add(self, obs):
        return {**obs, "guidance": self.scene.measure(self.shapes)} if isinstance(obs, dict) else obs

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._add(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._add(obs), reward, terminated, truncated, info

    def close(self):
        self.scene.close()
        return self.env.close()


def wrap(env, protocol=None):
    """The registered wrapper ``deva_bench.datasets.probe:wrap`` (``deva-bench record`` adds it)."""
    return GuidanceWrapper(env)
