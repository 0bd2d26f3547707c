"""What every MuJoCo scene hook shares: names, contacts, the table top, cameras/lights update, and
the pristine copy of the visual model fields for simulators that keep their model across resets.

A simulator hook (``deva_bench/perturb/hooks/<simulator>.py``) subclasses :class:`MujocoScene` and
sets ``model``/``data`` plus what is specific to its env (settling, joints, objects).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

# Visual model fields the visual axes write (camera, lighting, background); restored before every
# reset on simulators whose model survives a reset (``PERSISTENT_MODEL``).
VISUAL_FIELDS = ("cam_pos", "cam_quat", "cam_fovy", "light_pos", "light_dir", "light_diffuse",
                 "light_specular", "light_ambient", "mat_rgba", "tex_data")
HEADLIGHT_FIELDS = ("ambient", "diffuse", "specular")
PRISTINE_ATTR = "_deva_perturb_pristine"


@dataclass
class Contact:
    geom1: int
    geom2: int
    dist: float


class MujocoScene:
    """Generic MuJoCo access for the axes; subclasses set ``self.env``, ``self.protocol``,
    ``self.model``, ``self.data`` and implement the rest they support."""

    PERSISTENT_MODEL = False  # True: the model survives resets, so visual changes are undone before each
    TASK_LAYOUT = False       # True: layout moves through the task's own reset (see ``place_layout``)

    env = None
    protocol = None
    model: mujoco.MjModel
    data: mujoco.MjData

    # -- generic -------------------------------------------------------------------------------
    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def update_cameras_lights(self) -> None:
        """Recompute camera and light poses only (``mj_camlight``), not the kinematics: the other
        bodies keep the poses they were rendered at, so only what was changed renders differently."""
        mujoco.mj_camlight(self.model, self.data)

    def refresh(self) -> dict:
        """Re-render and re-read the observation from the current state (the env's own
        ``refresh_observation``)."""
        return self.env.refresh_observation()

    def settle_robot(self) -> None:
        """After robot_init set the arm joints: whatever the simulator needs so the robot starts
        there (default: nothing)."""

    def name(self, objtype, i: int) -> str:
        return mujoco.mj_id2name(self.model, objtype, int(i)) or ""

    def body_name(self, b: int) -> str:
        return self.name(mujoco.mjtObj.mjOBJ_BODY, b)

    # -- contacts ------------------------------------------------------------------------------
    def contacts(self) -> list[Contact]:
        d = self.data
        return [Contact(int(d.contact[i].geom1), int(d.contact[i].geom2), float(d.contact[i].dist))
                for i in range(d.ncon)]

    # -- table ---------------------------------------------------------------------------------
    def table_geoms(self) -> set[int]:
        """Geoms of the table (any body whose name or whose root body's name says "table")."""
        m = self.model
        return {g for g in range(m.ngeom)
                if "table" in self.body_name(m.geom_bodyid[g]).lower()
                or "table" in self.body_name(m.body_rootid[m.geom_bodyid[g]]).lower()
                or "table" in self.name(mujoco.mjtObj.mjOBJ_GEOM, g).lower()}

    def table_top_z(self) -> float:
        return self.table_top()[2]

    def table_top(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(xy min, xy max, top z) of the table's collision box the objects rest on (world-aligned
        bounds of a possibly rotated box); :meth:`table_fallback` when there is none."""
        m, d = self.model, self.data
        touched = {g for c in self.contacts() for g in (c.geom1, c.geom2)}
        best = None
        for g in sorted(self.table_geoms()):
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or m.geom_contype[g] == 0:
                continue
            ext = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g]
            pos = d.geom_xpos[g]
            cand = (g in touched, float(pos[2] + ext[2]), pos[:2] - ext[:2], pos[:2] + ext[:2])
            if best is None or cand[:2] > best[:2]:
                best = cand
        if best is None:
            return self.table_fallback()
        return best[2], best[3], best[1]

    def table_fallback(self) -> tuple[np.ndarray, np.ndarray, float]:
        return np.array([-0.5, -0.6]), np.array([0.5, 0.6]), 0.0

    # -- pristine visual model (simulators that keep their model across resets) -----------------
    def restore_pristine(self) -> list[int]:
        """Before a reset: the first call keeps a copy of the visual fields of this model; later
        calls write back every field that differs (and re-upload changed textures). Returns the
        texture ids re-uploaded. Writes nothing when nothing was changed (bit-identical control)."""
        m = self.model
        kept = getattr(self.env, PRISTINE_ATTR, None)
        if kept is None or kept[0] is not m:
            snap = {f: np.array(getattr(m, f)) for f in VISUAL_FIELDS}
            snap.update({f"headlight.{f}": np.array(getattr(m.vis.headlight, f)) for f in HEADLIGHT_FIELDS})
            setattr(self.env, PRISTINE_ATTR, (m, snap))
            return []
        snap = kept[1]
        changed_tex = []
        for f in VISUAL_FIELDS:
            cur = getattr(m, f)
            if np.array_equal(cur, snap[f]):
                continue
            if f == "tex_data":
                changed_tex = [t for t in range(m.ntex) if not np.array_equal(
                    cur[m.tex_adr[t]:m.tex_adr[t] + _tex_size(m, t)], snap[f][m.tex_adr[t]:m.tex_adr[t] + _tex_size(m, t)])]
            cur[...] = snap[f]
        for f in HEADLIGHT_FIELDS:
            cur = getattr(m.vis.headlight, f)
            if not np.array_equal(cur, snap[f"headlight.{f}"]):
                cur[...] = snap[f"headlight.{f}"]
        for t in changed_tex:
            self.upload_texture(t)
        return changed_tex

    def upload_texture(self, tex_id: int) -> None:
        raise NotImplementedError


def _tex_size(m, t: int) -> int:
    return int(m.tex_height[t]) * int(m.tex_width[t]) * int(m.tex_nchannel[t])
