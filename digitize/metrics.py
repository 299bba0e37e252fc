"""Accuracy of trajectories and maps against ground truth (evaluation only). Defined once here.

Trajectories are compared at equal stamps (the estimate's stamps must be among the truth's).
- ATE RMSE: position error after the rigid alignment (rotation + translation) that fits best.
- RPE %: translation error of the relative motion over 1 m of travel, per metre travelled.
- drift %: final position error (first poses aligned) over the path length.
- yaw drift: yaw error of the relative motion over 10 m of travel, degrees per 10 m (for
  shorter paths: the final yaw error scaled to 10 m).
Maps are compared with the scene mesh:
- accuracy: mean distance from map points to the truth surface.
- completeness: share of observable truth-surface samples within 5 cm / 20 cm of a map point.
  Observable: inside the 3D LiDAR's field of view and range, and not occluded, from some pose
  of the true trajectory - a surface no sensor pose could see cannot be asked of the map.
- Chamfer-L1: mean of accuracy and of the truth-to-map mean distance.
- occupancy IoU: of the free cells and of the occupied cells, against the truth grid.
A surface mesh made of a map (digitize.surface) is compared as a map is, its area sampled
uniformly for the accuracy, and the distance from each truth sample to the mesh itself for the
completeness (`surface_scores`).
"""

from __future__ import annotations

import math

import numpy as np

from digitize.grid import FREE, OCCUPIED, OccupancyGrid
from digitize.trajectory import Trajectory


def _matched(est: Trajectory, gt: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) estimate and truth poses at the estimate's stamps."""
    index = np.searchsorted(gt.stamps, est.stamps)
    index = np.clip(index, 0, len(gt) - 1)
    if len(est) == 0 or np.abs(gt.stamps[index] - est.stamps).max() > 1e-6:
        raise ValueError("every estimated stamp must be a stamp of the truth")
    return est.poses, gt.poses[index]


def rigid_alignment(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The 4x4 rigid transform minimizing ||T source - target|| (Kabsch/Umeyama, no scale)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((target - mu_t).T @ (source - mu_s))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    T = np.eye(4)
    T[:3, :3] = U @ D @ Vt
    T[:3, 3] = mu_t - T[:3, :3] @ mu_s
    return T


def ate_rmse(est: Trajectory, gt: Trajectory) -> float:
    e, g = _matched(est, gt)
    T = rigid_alignment(e[:, :3, 3], g[:, :3, 3])
    aligned = e[:, :3, 3] @ T[:3, :3].T + T[:3, 3]
    return float(np.sqrt(np.mean(np.sum((aligned - g[:, :3, 3]) ** 2, axis=1))))


def _travel(poses: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _segment_pairs(gt: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): j is the first pose at least `delta` metres of travel after i."""
    s = _travel(gt)
    j = np.searchsorted(s, s + delta)
    ok = j < len(s)
    return np.nonzero(ok)[0], j[ok]


def _relative_errors(e, g, i, j) -> np.ndarray:
    """(K, 4, 4) error of each relative motion i -> j."""
    rel_e = np.linalg.inv(e[i]) @ e[j]
    rel_g = np.linalg.inv(g[i]) @ g[j]
    return np.linalg.inv(rel_g) @ rel_e


def rpe_percent(est: Trajectory, gt: Trajectory, *, delta: float = 1.0) -> float:
    e, g = _matched(est, gt)
    i, j = _segment_pairs(g, delta)
    if len(i) == 0:
        return drift_percent(est, gt)
    s = _travel(g)
    err = np.linalg.norm(_relative_errors(e, g, i, j)[:, :3, 3], axis=1)
    return float(np.mean(err / (s[j] - s[i])) * 100)


def drift_percent(est: Trajectory, gt: Trajectory) -> float:
    e, g = _matched(est, gt)
    length = _travel(g)[-1]
    if length == 0:
        return 0.0
    final = (np.linalg.inv(g[0]) @ g[-1])[:3, 3] - (np.linalg.inv(e[0]) @ e[-1])[:3, 3]
    return float(np.linalg.norm(final) / length * 100)


def _yaw(R: np.ndarray) -> np.ndarray:
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def yaw_drift_deg_per_10m(est: Trajectory, gt: Trajectory) -> float:
    e, g = _matched(est, gt)
    i, j = _segment_pairs(g, 10.0)
    if len(i):
        return float(np.degrees(np.mean(np.abs(_yaw(_relative_errors(e, g, i, j))))))
    length = _travel(g)[-1]
    if length == 0:
        return 0.0
    final = np.linalg.inv(np.linalg.inv(g[0]) @ g[-1]) @ (np.linalg.inv(e[0]) @ e[-1])
    return float(abs(math.degrees(_yaw(final))) / length * 10)


def observable_samples(mesh, sensor_poses: np.ndarray, *, count: int = 100_000,
                       vertical_fov_deg: float = 30.0, max_range: float = 8.0,
                       min_range: float = 0.1, seed: int = 0) -> np.ndarray:
    """Truth-surface samples (M, 3) that some sensor pose (K, 4, 4, T_world_sensor) could see."""
    import open3d as o3d
    import trimesh

    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    seen = np.zeros(len(samples), bool)
    half = math.radians(vertical_fov_deg / 2) + math.radians(1.0)
    for T in sensor_poses:
        todo = ~seen
        d = samples[todo] - T[:3, 3]
        r = np.linalg.norm(d, axis=1)
        local = d @ T[:3, :3]
        elevation = np.arcsin(np.clip(local[:, 2] / np.maximum(r, 1e-9), -1, 1))
        candidate = (r >= min_range) & (r <= max_range) & (np.abs(elevation) <= half)
        if not candidate.any():
            continue
        dirs = d[candidate] / r[candidate, None]
        rays = np.hstack([np.tile(T[:3, 3], (len(dirs), 1)), dirs]).astype(np.float32)
        t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        visible = t_hit >= r[candidate] - 0.01
        idx = np.nonzero(todo)[0][candidate]
        seen[idx[visible]] = True
    return samples[seen].astype(np.float32)


def map_scores(points: np.ndarray, mesh, truth_samples: np.ndarray) -> dict[str, float]:
    """accuracy_m, completeness at 5 and 20 cm, chamfer_l1_m of a map (N, 3) against truth."""
    from scipy.spatial import cKDTree

    to_truth = distances_to_triangles(mesh.vertices, mesh.faces, points)
    to_map, _ = cKDTree(points).query(truth_samples, workers=-1)
    accuracy = float(np.mean(to_truth))
    return {"map_accuracy_m": accuracy,
            "map_completeness_5cm": float(np.mean(to_map <= 0.05)),
            "map_completeness_20cm": float(np.mean(to_map <= 0.20)),
            "chamfer_l1_m": float((accuracy + np.mean(to_map)) / 2)}


def surface_scores(vertices: np.ndarray, faces: np.ndarray, mesh, truth_samples: np.ndarray, *,
                   count: int = 200_000, seed: int = 0) -> dict[str, float]:
    """mesh_accuracy_m (mean distance from `count` samples of the surface (V, 3), (F, 3) to
    the truth `mesh`), mesh_completeness at 5 and 20 cm (of `truth_samples` within that of the
    surface), mesh_faces and mesh_area_m2."""
    import trimesh

    surface = trimesh.Trimesh(vertices, faces, process=False)
    on_surface, _ = trimesh.sample.sample_surface(surface, count, seed=seed)
    to_truth = distances_to_triangles(mesh.vertices, mesh.faces, on_surface)
    to_surface = distances_to_triangles(vertices, faces, truth_samples)
    return {"mesh_accuracy_m": float(np.mean(to_truth)),
            "mesh_completeness_5cm": float(np.mean(to_surface <= 0.05)),
            "mesh_completeness_20cm": float(np.mean(to_surface <= 0.20)),
            "mesh_faces": len(faces), "mesh_area_m2": float(surface.area)}


def distances_to_triangles(vertices: np.ndarray, faces: np.ndarray,
                           points: np.ndarray) -> np.ndarray:
    """(N,) distance from each point (N, 3) to the nearest of the triangles (V, 3), (F, 3)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def occupancy_iou(estimate: OccupancyGrid, truth: OccupancyGrid) -> dict[str, float]:
    """IoU of the free and of the occupied cells, the estimate sampled at the truth's cells."""
    xs, ys = truth.centers()
    gx, gy = np.meshgrid(xs, ys)
    sampled = estimate.at(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(truth.shape)
    out = {}
    for name, value in (("free", FREE), ("occupied", OCCUPIED)):
        a, b = sampled == value, truth.data == value
        union = np.logical_or(a, b).sum()
        out[f"occupancy_iou_{name}"] = float(np.logical_and(a, b).sum() / union) if union else 1.0
    return out
