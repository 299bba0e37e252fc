"""The mission's clouds against the house: every return each robot fused, and its static cloud.

    .venv/bin/python benchmarks/bench_clouds.py [--seeds 1] [--robots 3] [--generated]

Runs the default house at the full fidelity, three collaborating robots and three alone (the
demo's mission is seed 0 with collaboration), or with --generated generated house k with seed
k, for k below --seeds, and scores, in the same process, both clouds of
each mission: every return the robots fused (the baseline), and what `robot_<k>.pcd` holds, the
static cloud (`RobotMapper.static_cloud`: without what a robot's 2D LiDAR later saw through).
Each row is the robots' clouds together in the world frame (their known start poses): points,
those within a teammate's body as it truly was when they were first seen (at a body's height),
those on a victim, a wall or furniture (within 3 cm of its surface), the mean distance to the
house's surfaces and the share of them within 5 cm. Then `merged.pcd` as written, and how many
clouds merge_maps confirmed at their known start poses and refined. The missions are recorded
(`--mcap`), and each robot's recording is digitized again with `scan --bag` (its points, scan
and wheel odometry topics; `digitize.bag_scan.scan_bag`), both ways: every return, and the
static cloud. A bag says nothing of where the teammates were, which the mission's robots heard
over the radio. The static clouds are then merged at their start poses as `mustaksheef merge
--init --keep-initial` does, without (the baseline) and with each robot's estimated track
(`--tracks`: what lay in a teammate's body when first seen is left out). Truth is read here,
for scoring only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from digitize.bag_scan import scan_bag  # noqa: E402
from digitize.merge import RobotMap, merge_maps  # noqa: E402
from digitize.metrics import map_scores  # noqa: E402
from digitize.pcd import read_pcd  # noqa: E402
from digitize.trajectory import read_tum  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.evaluation import in_body  # noqa: E402
from sim.mission import MissionConfig, run_mission  # noqa: E402
from sim.scene import MATERIALS, generate_house, load_scene, scene_mesh  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
ON_SURFACE = 0.03   # m: a point this near a surface lies on it


class _House:
    """A house's surfaces, sampled, each sample with its material."""

    def __init__(self, scene):
        import trimesh
        from scipy.spatial import cKDTree

        self.mesh = scene_mesh(scene)
        self.samples, faces = trimesh.sample.sample_surface(self.mesh, 400_000, seed=0)
        self.material = self.mesh.face_attributes["material"][faces]
        self.tree = cKDTree(self.samples)

    def on(self, points: np.ndarray) -> dict[str, int]:
        d, nearest = self.tree.query(points)
        on = d < ON_SURFACE
        counts = np.bincount(self.material[nearest[on]], minlength=len(MATERIALS))
        return {name: int(counts[k]) for k, name in enumerate(MATERIALS)}


def _in_bodies(clouds, truths, robot) -> int:
    """Points of each robot's cloud within a teammate's body as it truly was when first seen
    (`sim.evaluation.in_body`)."""
    return sum(int(in_body(points, fields["first_seen"], truth, robot).sum())
               for k, (points, fields) in clouds.items()
               for mate, truth in truths.items() if mate != k)


def _by_robot(points: np.ndarray, fields: dict, robots) -> dict:
    """A merged cloud's points and first_seen, robot by robot (its `robot` field), as
    `_in_bodies` takes them."""
    whose = fields["robot"]
    return {k: (points[whose == k], {"first_seen": fields["first_seen"][whose == k]})
            for k in robots}


def _score(house: _House, points: np.ndarray) -> dict:
    s = map_scores(points.astype(np.float64), house.mesh, house.samples)
    return {"points": len(points), "accuracy_mm": 1000 * s["map_accuracy_m"],
            "completeness_5cm": s["map_completeness_5cm"], **house.on(points)}


def _mission(house: _House, scene, robots: int, collab: bool, seed: int, out: Path) -> dict:
    raw = {}

    def watch(t, snapshot):
        if snapshot.done:
            raw.update(snapshot.clouds("every-return"))

    summary = run_mission(scene=scene, out=out, watch=watch, mcap=True,
                          mission=MissionConfig(robots=robots, collab=collab, seed=seed)).summary
    static = {}
    for k in range(robots):
        cloud = read_pcd(out / f"robot_{k}.pcd")
        static[k] = (cloud.points, cloud.fields)
    truths = {k: read_tum(out / f"trajectory_{k}_gt.tum") for k in range(robots)}
    row = {}
    for name, clouds in (("every return", raw), ("static", static)):
        together = np.concatenate([p for p, _ in clouds.values()])
        row[name] = {**_score(house, together),
                     "in_bodies": _in_bodies(clouds, truths, SimConfig().robot)}
    merged = read_pcd(out / "merged.pcd")
    parts = _by_robot(merged.points, merged.fields, range(robots))
    placed = [m for m in summary["merge"].get("inputs", [])[1:] if m["status"] == "merged"]
    refined = sum(m["refined"] for m in placed)
    row["merged.pcd"] = {**_score(house, merged.points), "confirmed": len(placed) - refined,
                         "refined": refined,
                         "in_bodies": _in_bodies(parts, truths, SimConfig().robot)}
    row["max_duration_s"] = summary["max_duration_s"]
    row["bags"] = _bags(house, out, robots, truths)
    return row


def _bags(house: _House, out: Path, robots: int, truths: dict) -> dict:
    """Each robot's recording through `scan --bag`, every return and static: rows as above."""
    row, static = {}, {}
    for kind in ("every-return", "static"):
        clouds = static if kind == "static" else {}
        for k in range(robots):
            folder = out / f"bag_{k}_{kind}"
            scan_bag(bag=out / "run.mcap", points_topic=f"/robot_{k}/points",
                     scan_topic=f"/robot_{k}/scan", odom_topic=f"/robot_{k}/wheel_odom",
                     out=folder, cloud=kind)
            cloud = read_pcd(folder / "scan.pcd")
            since = read_tum(folder / "trajectory_est.tum").stamps[0]   # first_seen's zero
            clouds[k] = (cloud.points, {**cloud.fields,
                                        "first_seen": cloud.fields["first_seen"] + since})
        together = np.concatenate([p for p, _ in clouds.values()])
        row[kind.replace("-", " ")] = {**_score(house, together),
                                       "in_bodies": _in_bodies(clouds, truths, SimConfig().robot)}
    tracks = [read_tum(out / f"bag_{k}_static" / "trajectory_est.tum") for k in range(robots)]
    for name, trails in (("merged", {}),
                         ("merged, tracks", {"tracks": tracks, "body": SimConfig().robot.body()})):
        row[name] = _merged_bags(house, static, truths, trails)
    return row


def _merged_bags(house: _House, clouds: dict, truths: dict, trails: dict) -> dict:
    """The static clouds merged as `mustaksheef merge --init --keep-initial` does at their
    start poses (the bags' map frame is the world's), with `--tracks` when `trails` has them."""
    maps = [RobotMap(p, f["intensity"], first_seen=f["first_seen"]) for p, f in clouds.values()]
    result = merge_maps(maps, initial=[np.eye(4)] * len(maps), keep_initial=True, **trails)
    parts = _by_robot(result.points, result.fields, clouds)
    return {**_score(house, result.points),
            "confirmed": sum(r is False for r in result.refined[1:]),
            "refined": sum(r is True for r in result.refined[1:]),
            "in_bodies": _in_bodies(parts, truths, SimConfig().robot),
            "left_out": sum(result.left_out or [])}


def _print_rows(case: str, rows: list[dict], clouds: tuple[str, ...]) -> None:
    def med(cloud, key):
        return statistics.median(r[cloud][key] for r in rows)

    for cloud in clouds:
        bodies = f"{med(cloud, 'in_bodies'):.0f}"
        if cloud.startswith("merged"):
            bodies += (f" ({med(cloud, 'confirmed'):.0f} confirmed, "
                       f"{med(cloud, 'refined'):.0f} refined)")
        ratio = f"{med('every return', 'accuracy_mm') / med('static', 'accuracy_mm'):.2f}x" \
            if cloud == "static" else ""
        print(f"| {case} | {cloud} | {med(cloud, 'points'):.0f} | {bodies} | "
              f"{med(cloud, 'victim'):.0f} | {med(cloud, 'wall'):.0f} | "
              f"{med(cloud, 'furniture'):.0f} | {med(cloud, 'accuracy_mm'):.1f} mm | "
              f"{100 * med(cloud, 'completeness_5cm'):.2f} % | {ratio} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--generated", action="store_true",
                        help="generated houses 0 to seeds - 1, not the default house")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    if args.generated:
        scenes = [generate_house(seed) for seed in range(args.seeds)]
    else:
        scenes = [load_scene(REPO / "data" / "scenes" / "house.yaml")] * args.seeds
    houses = {}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for collab in (True, False):
            case = f"{args.robots} {'collaborating' if collab else 'alone'}"
            results[case] = []
            for seed, scene in enumerate(scenes):
                house = houses.setdefault(id(scene), _House(scene))
                results[case].append(_mission(house, scene, args.robots, collab, seed,
                                              Path(tmp) / f"{case}_{seed}".replace(" ", "_")))
    where = "generated houses" if args.generated else "default house"
    print(f"{where}, full fidelity, seeds 0-{args.seeds - 1} (medians over the seeds)\n")
    print("| case | cloud | points | in a teammate's body | on a victim | on walls | on furniture "
          "| mean distance | within 5 cm | every return / static: distance |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for case, rows in results.items():
        _print_rows(case, rows, ("every return", "static", "merged.pcd"))
        if all("bags" in r for r in rows):
            _print_rows(f"{case}, each recording through scan --bag", [r["bags"] for r in rows],
                        ("every return", "static", "merged", "merged, tracks"))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
