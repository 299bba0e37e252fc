"""A mission's files (DESIGN.md's list): each robot's cloud (static, or every return: the
mission's `cloud`) and trajectories, the merged cloud checked by merge_maps, the team's map and
partition picture, the replay log and the config used; each written to a temporary name, then
renamed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from digitize.atomic import atomic_open, write_text
from digitize.grid import OccupancyGrid
from digitize.merge import merge_grids
from digitize.trails import trail_masks
from digitize.trajectory import Trajectory, poses_from_planar

if TYPE_CHECKING:
    from sim.config import RobotConfig, SimConfig
    from sim.evaluation import Evaluator
    from sim.mission import MissionConfig, _Replay, _Robot


def team_map(robots: list[_Robot]) -> OccupancyGrid | None:
    """The robots' own grids merged: the team's map, as a viewer or a recording shows it."""
    grids = [r.agent.perception.mapper.grid.to_grid() for r in robots
             if len(r.agent.perception.mapper.grid.log_odds)]
    return merge_grids([(g, np.eye(4)) for g in grids]) if grids else None


def write_outputs(out: Path, robots: list[_Robot], evaluator: Evaluator, summary: dict,
                  replay: _Replay, mission: MissionConfig, sim: SimConfig, sources
                  ) -> list[Path]:
    """Every file of DESIGN.md's list; each written to a temporary name, then renamed. sim:
    the simulation config as given to `run_mission`."""
    from digitize.pcd import write_pcd
    from digitize.trajectory import write_tum
    from sim.picture import draw_partition

    files = []
    clouds, tracks = [], []
    for r in robots:
        points, fields = r.agent.perception.mapper.cloud_of(mission.cloud)
        write_pcd(out / f"robot_{r.index}.pcd", points, fields=fields)
        clouds.append((points, fields))
        estimate = r.agent.perception.mapper.trajectory()
        tracks.append(estimate)
        truth_xy = r.truth.at(estimate.stamps)
        write_tum(out / f"trajectory_{r.index}_est.tum", estimate)
        write_tum(out / f"trajectory_{r.index}_gt.tum",
                  Trajectory(estimate.stamps, poses_from_planar(*truth_xy.T)))
        files += [out / f"robot_{r.index}.pcd", out / f"trajectory_{r.index}_est.tum",
                  out / f"trajectory_{r.index}_gt.tum"]
        summary.setdefault("ate_rmse_m", []).append(_ate(estimate, truth_xy))
    # A static merged cloud leaves out the teammates' trails too; every return is every return.
    trails = tracks if mission.cloud == "static" else None
    merged_points, merged_fields, merge_note = merged_cloud(clouds, mission, tracks=trails,
                                                            robot=sim.robot)
    summary["merge"] = merge_note
    write_pcd(out / "merged.pcd", merged_points, fields=merged_fields)
    team = team_map(robots)
    if team is None:   # ended before the first sweep: nothing is known yet
        resolution = robots[0].agent.perception.mapper.grid.resolution
        team = OccupancyGrid(np.full((1, 1), -1, np.int8), resolution, (0.0, 0.0))
    team.save(out)
    draw_partition(out / "partition.png", team, robots, scene=evaluator.scene)
    files += [out / "merged.pcd", out / "map.pgm", out / "map.yaml", out / "partition.png"]
    with atomic_open(out / "replay.jsonl", "w") as f:
        header = {"scene": evaluator.scene.name, "robots": len(robots),
                  "fidelity": mission.fidelity, "collab": mission.collab,
                  "victims": [list(v.position) for v in evaluator.scene.victims]}
        f.write(json.dumps(header) + "\n")
        for line in replay.lines:
            f.write(line + "\n")
        for r in robots:
            for event in r.agent.status.events:
                f.write(json.dumps({"robot": r.index, "event": event}) + "\n")
    # The simulation config as given, not as the fast fidelity changes it (the mission's
    # fast_* fields say how): `mission --config` takes the file back to repeat the run.
    used = {"mission": mission.model_dump(mode="json"), **(sources or {}),
            "sim": sim.model_dump(mode="json")}
    write_text(out / "config.yaml", yaml.safe_dump(used, sort_keys=False))
    files += [out / "replay.jsonl", out / "config.yaml"]
    return files


def _ate(estimate: Trajectory, truth_xy: np.ndarray) -> float | None:
    """RMSE of the estimated positions against the true ones (same world frame: no alignment,
    the start pose is known)."""
    if len(estimate) == 0:
        return None
    err = estimate.poses[:, :2, 3] - truth_xy[:, :2]
    return round(float(np.sqrt((err ** 2).sum(axis=1).mean())), 4)


def _merge_method(evidence: dict) -> str:
    """What merge_maps did to `merged.pcd`, from its report: the clouds whose known start poses
    it confirmed, and those it refined (a cloud it refused stays at its known pose)."""
    placed = [m for m in evidence["inputs"][1:] if m["status"] == "merged"]
    kept = [m["file"] for m in placed if not m["refined"]]
    refined = [m["file"] for m in placed if m["refined"]]
    if not placed:
        return "known start poses; merge_maps placed none (see pairs)"
    method = "known start poses"
    if kept:
        method += f", confirmed by merge_maps for {', '.join(kept)}"
    if refined:
        method += f"; {', '.join(refined)} refined by merge_maps"
    return method


def merged_cloud(clouds, mission: MissionConfig, *, tracks=None, robot: RobotConfig | None = None):
    """All robots' clouds in the world frame; with their estimated `tracks` and `robot`'s
    body, without the teammates' trails (`without_trails`). The maps already share the frame
    through the known start poses; at full fidelity merge_maps checks each pair there, refines
    those that fail the checks, and its evidence is kept (a map it cannot place stays at its
    known pose)."""
    left_out = None
    if tracks is not None:
        clouds, left_out = without_trails(clouds, tracks, robot)
    transforms = [np.eye(4) for _ in clouds]
    note = {"method": "known start poses"}
    usable = [k for k, (p, _) in enumerate(clouds) if len(p) >= 100]
    if mission.fidelity == "full" and len(usable) >= 2:
        from digitize.merge import MergeError, RobotMap, merge_maps, report
        names = [f"robot_{k}" for k in usable]
        try:
            result = merge_maps([RobotMap(clouds[k][0], clouds[k][1]["intensity"])
                                 for k in usable], initial=[np.eye(4)] * len(usable),
                                names=names, keep_initial=True)
        except MergeError as exc:
            note["refinement"] = f"not refined: {exc}"
        else:
            for k, T in zip(usable, result.transforms, strict=True):
                if T is not None:
                    transforms[k] = T
            evidence = report(result, names)
            note = {"method": _merge_method(evidence), **evidence}
    parts = []
    for k, (points, _) in enumerate(clouds):
        T = transforms[k]
        parts.append((points @ T[:3, :3].T + T[:3, 3]).astype(np.float32))
    fields = {name: np.concatenate([f[name] for _, f in clouds])
              for name in ("intensity", "first_seen")}
    fields["robot"] = np.concatenate([np.full(len(p), k, np.uint8)
                                      for k, (p, _) in enumerate(clouds)])
    if left_out is not None:
        note["teammate_points_left_out"] = left_out
    return np.concatenate(parts), fields, note


def without_trails(clouds, tracks, robot: RobotConfig, *, margin: float = 0.02):
    """Each robot's cloud (points, fields with `first_seen` on the tracks' clock) without what
    lay in a teammate's body (`robot.body(margin)`) when it was first seen, by that teammate's
    own estimated track (`tracks`: a Trajectory per robot; `digitize.trails.trail_masks`). A
    body no word told of (robots alone, or out of radio range) left a trail in the cloud where
    the teammates' clouds hold floor, and merge_maps refused clouds of robots alone on those
    conflicts (in generated house 0, about 3 % against its 2 %). Returns the clouds and how
    many points were left out."""
    masks = trail_masks([(p, f["first_seen"]) for p, f in clouds], tracks, robot.body(margin))
    kept = [(points[~drop], {n: v[~drop] for n, v in fields.items()}) if drop.any()
            else (points, fields) for (points, fields), drop in zip(clouds, masks, strict=True)]
    return kept, int(sum(drop.sum() for drop in masks))
