"""camera: the third-person camera orbits its look-at point, changes distance, tilts, zooms."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from deva_bench.perturb.base import SceneWrapper
from deva_bench.perturb.draw import band
from deva_bench.perturb.ranges import CAMERA


def look_at_quat(pos: np.ndarray, target: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """MuJoCo camera quaternion (w, x, y, z) looking from ``pos`` at ``target`` (world up = +z),
    rolled by ``roll_rad`` about the optical axis. MuJoCo cameras look along their -z axis."""
    back = pos - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    right, up = c * right + s * up, -s * right + c * up
    mat = np.stack([right, up, back], axis=1)  # columns: camera x, y, z in world
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, mat.reshape(-1))
    return q


def look_at_point(pos: np.ndarray, quat: np.ndarray, table_z: float) -> np.ndarray:
    """Where the optical axis meets the table plane (1 m ahead if it never does)."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    forward = -mat.reshape(3, 3)[:, 2]
    if forward[2] < -1e-6:
        t = (table_z - pos[2]) / forward[2]
        if t > 0:
            return pos + t * forward
    return pos + forward


def own_roll(pos: np.ndarray, quat: np.ndarray, pivot: np.ndarray) -> float:
    """The camera's roll about its optical axis relative to the world-up look-at frame (radians;
    0 for an upright camera, pi for Meta-World's upside-down corner cameras). Below 1e-6: 0."""
    mat, ref = np.zeros(9), np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    mujoco.mju_quat2Mat(ref, look_at_quat(pos, pivot))
    x, r = mat.reshape(3, 3), ref.reshape(3, 3)
    roll = math.atan2(float(x[:, 0] @ r[:, 1]), float(x[:, 0] @ r[:, 0]))
    return 0.0 if abs(roll) < 1e-6 else roll


def orbit(pos: np.ndarray, pivot: np.ndarray, yaw_deg: float, pitch_deg: float, dist_m: float) -> np.ndarray:
    """Camera position moved on a sphere around ``pivot``: azimuth +yaw, elevation +pitch, radius +dist."""
    v = pos - pivot
    r = float(np.linalg.norm(v))
    az = math.atan2(v[1], v[0]) + math.radians(yaw_deg)
    el = math.asin(max(-1.0, min(1.0, v[2] / r))) + math.radians(pitch_deg)
    el = max(math.radians(5.0), min(math.radians(85.0), el))
    r = max(0.2, r + dist_m)
    return pivot + r * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


class CameraPerturbation(SceneWrapper):
    axis = "camera"

    def perturb(self, scene, rng, level):
        m = scene.model
        draws = {k: band(rng, CAMERA[k], level) for k in ("yaw_deg", "pitch_deg", "distance_m", "roll_deg", "fovy_deg")}
        table_z = scene.table_top_z()
        out = {**draws, "cameras": {}}
        for cam, cid in scene.camera_ids(self.camera_scope):
            if m.cam_bodyid[cid] != 0:
                # a camera mounted on a moving body (wrist): only tilt and zoom in its own frame
                q = np.array(m.cam_quat[cid])
                rot = np.zeros(4)
                mujoco.mju_axisAngle2Quat(rot, np.array([0.0, 0.0, 1.0]), math.radians(draws["roll_deg"]))
                new_q = np.zeros(4)
                mujoco.mju_mulQuat(new_q, q, rot)
                m.cam_quat[cid] = new_q
                m.cam_fovy[cid] = float(np.clip(m.cam_fovy[cid] + draws["fovy_deg"], 10.0, 120.0))
                out["cameras"][cam] = {"mode": "tilt+fovy", "quat": new_q, "fovy": float(m.cam_fovy[cid])}
                continue
            pos, quat = np.array(m.cam_pos[cid]), np.array(m.cam_quat[cid])
            pivot = look_at_point(pos, quat, table_z)
            new_pos = orbit(pos, pivot, draws["yaw_deg"], draws["pitch_deg"], draws["distance_m"])
            roll0 = own_roll(pos, quat, pivot)  # keep the camera's own roll (upside-down cameras stay so)
            new_q = look_at_quat(new_pos, pivot, roll0 + math.radians(draws["roll_deg"]))
            m.cam_pos[cid] = new_pos
            m.cam_quat[cid] = new_q
            m.cam_fovy[cid] = float(np.clip(m.cam_fovy[cid] + draws["fovy_deg"], 10.0, 120.0))
            out["cameras"][cam] = {"mode": "orbit", "pivot": pivot, "pos_before": pos, "pos": new_pos,
                                   "quat_before": quat, "quat": new_q, "own_roll_rad": roll0, "fovy": float(m.cam_fovy[cid]),
                                   "moved_m": float(np.linalg.norm(new_pos - pos))}
        scene.update_cameras_lights()
        return out
