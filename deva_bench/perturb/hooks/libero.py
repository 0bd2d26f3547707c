"""LIBERO (robosuite 1.4 + MuJoCo 3) scene hook: cameras, lights, textures, joints, objects.

Everything here acts on the live MjModel/MjData after a reset; LIBERO's hard reset rebuilds the
model (and its render context) on the next reset, so nothing leaks into later episodes.
"""
from __future__ import annotations

import mujoco
import numpy as np

from deva_bench.perturb.hooks.mujoco_scene import Contact, MujocoScene  # noqa: F401 (Contact: re-export)

ROBOT_PREFIXES = ("robot", "gripper", "mount")
WRIST_MARKERS = ("eye_in_hand", "wrist")


class LiberoScene(MujocoScene):
    """Hook over one ``LiberoEnv`` (unwrapped) for the current episode."""

    def __init__(self, env, protocol):
        self.env = env
        self.protocol = protocol
        self.rs = env.sim.env            # robosuite env
        self.sim = self.rs.sim           # robosuite MjSim (replaced at every hard reset)
        self.model: mujoco.MjModel = self.sim.model._model
        self.data: mujoco.MjData = self.sim.data._data

    # -- generic -------------------------------------------------------------------------------
    def forward(self) -> None:
        self.sim.forward()

    def settle(self, n: int) -> None:
        """``n`` steps of the suite's settle action (not counted in the step cap)."""
        a = np.asarray(self.protocol.settle_action, dtype=np.float64)
        for _ in range(int(n)):
            self.env.sim.step(a.copy())

    # -- cameras -------------------------------------------------------------------------------
    def camera_ids(self, scope: str = "third_person") -> list[tuple[str, int]]:
        """The env's observation cameras (wrist cameras only with ``scope="all"``)."""
        out = []
        for cam in self.env.cameras:
            if scope != "all" and any(m in cam for m in WRIST_MARKERS):
                continue
            out.append((cam, mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, cam)))
        return out

    def table_fallback(self) -> tuple[np.ndarray, np.ndarray, float]:
        """robosuite's table_offset/table_full_size when no table box is found."""
        off = np.asarray(getattr(self.rs, "table_offset", (0, 0, 0.9)), dtype=float)
        half = np.asarray(getattr(self.rs, "table_full_size", (1.0, 1.2, 0.05)), dtype=float)[:2] / 2
        return off[:2] - half, off[:2] + half, float(off[2])

    # -- robot ---------------------------------------------------------------------------------
    def is_robot_body(self, b: int) -> bool:
        return self.body_name(b).startswith(ROBOT_PREFIXES)

    def robot_geoms(self) -> set[int]:
        m = self.model
        return {g for g in range(m.ngeom) if self.is_robot_body(m.geom_bodyid[g])}

    def arm_joints(self) -> list[tuple[str, int, int, np.ndarray]]:
        """(name, qpos address, dof address, range) of the robot's arm joints."""
        m = self.model
        out = []
        for jname in self.arm_joint_names():
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
            out.append((jname, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), np.array(m.jnt_range[j])))
        return out

    def arm_joint_names(self) -> list[str]:
        return list(self.rs.robots[0].robot_joints)

    # -- objects -------------------------------------------------------------------------------
    def scene_objects(self) -> dict:
        """robosuite's movable objects by name (LIBERO: ``objects_dict``)."""
        return dict(getattr(self.rs, "objects_dict", {}))

    def fixture_names(self) -> list[str]:
        return list(getattr(self.rs, "fixtures_dict", {}))

    def movable_objects(self) -> dict[str, dict]:
        """Objects with a free joint: name → {body, qpos address, geoms}."""
        m = self.model
        out = {}
        for name, obj in self.scene_objects().items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, obj.root_body)
            for jname in obj.joints:
                j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
                if j >= 0 and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                    root = int(m.body_rootid[b])
                    geoms = {g for g in range(m.ngeom) if int(m.body_rootid[m.geom_bodyid[g]]) == root}
                    out[name] = {"body": b, "qpos": int(m.jnt_qposadr[j]), "dof": int(m.jnt_dofadr[j]),
                                 "geoms": geoms}
                    break
        return out

    # -- background ----------------------------------------------------------------------------
    def background_materials(self) -> list[int]:
        """Materials of the arena's geoms (floor, walls, table): not robot, object or fixture."""
        m = self.model
        owned = [*self.scene_objects(), *self.fixture_names()]
        mats = []
        for g in range(m.ngeom):
            body = self.body_name(m.geom_bodyid[g])
            if body.startswith(ROBOT_PREFIXES) or any(body.startswith(o) for o in owned):
                continue
            mid = int(m.geom_matid[g])
            if mid >= 0 and mid not in mats:
                mats.append(mid)
        return mats

    def upload_texture(self, tex_id: int) -> None:
        """Send a changed ``tex_data`` to the offscreen render context (mujoco 3: no TextureModder)."""
        ctx = self.sim._render_context_offscreen
        if ctx is not None:  # robosuite's own upload_texture passes its wrapper model: call MuJoCo directly
            ctx.gl_ctx.make_current()
            mujoco.mjr_uploadTexture(self.model, ctx.con, int(tex_id))

