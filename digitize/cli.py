"""The `mustaksheef` command. Each command validates its input, then calls one library function.

Bad input gets one line on stderr and exit code 2; heavy libraries are imported inside commands.
"""

from __future__ import annotations

import contextlib
import logging
import shlex
import sys
from pathlib import Path

import numpy as np
import typer

try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as _click
except ImportError:  # pragma: no cover - older typer uses click itself
    import click.exceptions as _click

from digitize.errors import MustaksheefError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None,
                  help="Multi-robot search and 3D digitization: simulated houses, dual LiDAR, PCD.")

# The default house, for commands that take --scene or run on it.
DEFAULT_SCENE = Path(__file__).resolve().parent.parent / "data" / "scenes" / "house.yaml"
EXIT_BAD_INPUT = 2
EXIT_UNMERGED = 3
_NO_ARGS_IS_HELP = getattr(_click, "NoArgsIsHelpError", ())


@contextlib.contextmanager
def _bad_input_is_one_line():
    try:
        yield
    except MustaksheefError as exc:
        print(f"mustaksheef: {exc}", file=sys.stderr)
        raise typer.Exit(EXIT_BAD_INPUT) from None


@contextlib.contextmanager
def _scene_named(scene):
    """A scene problem found only once the robots stand in the world (two start poses whose
    bodies touch) still names the scene file; one found reading it names it already."""
    from sim.errors import SceneError

    name = scene or "generated house"
    try:
        yield
    except SceneError as exc:
        if str(exc).startswith(f"{name}: "):
            raise
        raise SceneError(f"{name}: {exc}") from None


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="log what happens")):
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


@app.command()
def scan(
    ctx: typer.Context,
    scene: Path = typer.Option(None, "--scene", help="scene YAML file"),
    route: Path = typer.Option(None, "--route", help="route YAML file (speed, waypoints)"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    seed: int = typer.Option(0, "--seed", min=0, help="noise seed: same seed, same frames"),
    frames: bool = typer.Option(False, "--frames", help="also write each 3D frame to OUT/frames/"),
    config: Path = typer.Option(None, "--config",
                                help="a scan's config.yaml, to run it again (the options given "
                                     "here win), or YAML overriding the simulation config"),
    raycast: str = typer.Option(None, "--raycast", help="ray-cast backend: embree or pybullet"),
    pose: str = typer.Option("lidar", "--pose",
                             help="poses the map is built at: lidar (odometry), wheel or truth"),
    mcap: bool = typer.Option(False, "--mcap", help="also record OUT/run.mcap (ROS 2 messages)"),
    mesh: bool = typer.Option(False, "--mesh", help="also write OUT/scan.ply: the cloud's "
                              "surface as a triangle mesh (as mustaksheef mesh OUT makes it)"),
    cloud: str = typer.Option("static", "--cloud",
                              help="scan.pcd: static (without what the 2D LiDAR later saw "
                                   "through: someone walking past) or every-return"),
    bag: Path = typer.Option(None, "--bag",
                             help="digitize a ROS bag (MCAP, sqlite3 or ROS 1) instead of a scene"),
    points_topic: str = typer.Option(None, "--points-topic", help="with --bag: PointCloud2 topic"),
    scan_topic: str = typer.Option(None, "--scan-topic", help="with --bag: LaserScan topic"),
    odom_topic: str = typer.Option(None, "--odom-topic",
                                   help="with --bag: Odometry topic (prior and deskew)"),
):
    """Drive one robot along a route (or read a bag); write OUT/scan.pcd, trajectory, map."""
    if bag is not None:
        _scan_bag(bag, out, points_topic, scan_topic, odom_topic, cloud,
                  given={"--scene": scene, "--route": route, "--mcap": mcap or None,
                         "--frames": frames or None, "--config": config, "--raycast": raycast,
                         "--mesh": mesh or None,
                         "--seed": _given(ctx, "seed") or None,
                         "--pose": _given(ctx, "pose") or None})
        return
    with _bad_input_is_one_line():
        from digitize.mapping import check_cloud_kind
        from digitize.odometry import OdometryConfig
        from sim.config import SimConfig, read_run_config
        from sim.errors import ConfigError
        from sim.route import load_route
        from sim.scan import run_scan
        from sim.scene import load_scene
        from sim.yamlio import as_model

        given = read_run_config(config, ("seed", "pose", "cloud", "scene", "route", "sim",
                                         "odometry"))
        taken: set[str] = set()   # the options the file gave

        def from_file(name: str, value, kind: type):
            """The option's value; where it is not given, the file's, if it has one."""
            if name not in given or _given(ctx, name):
                return value
            value = given[name]
            if not isinstance(value, kind) or isinstance(value, bool) or \
                    (kind is int and value < 0):
                what = "a whole number >= 0" if kind is int else "a file's path or a name"
                raise ConfigError(f"{config}: {name}: expected {what}, got {value!r}")
            taken.add(name)
            return value

        scene, route = from_file("scene", scene, str), from_file("route", route, str)
        seed, pose = from_file("seed", seed, int), from_file("pose", pose, str)
        cloud = from_file("cloud", cloud, str)
        for flag, value in (("--scene", scene), ("--route", route)):
            if value is None:
                raise ConfigError(f"{flag} is required (or --bag to digitize a recording)")
        scene, route = Path(scene), Path(route)
        for flag, value in (("--points-topic", points_topic), ("--scan-topic", scan_topic),
                            ("--odom-topic", odom_topic)):
            if value is not None:
                raise ConfigError(f"{flag} goes with --bag")
        cfg = given.get("sim", SimConfig())
        odometry = as_model(given.get("odometry") or {}, OdometryConfig, ConfigError, config,
                            "odometry")
        if raycast is not None:
            if raycast not in ("embree", "pybullet"):
                raise ConfigError(f"--raycast: {raycast!r} is not one of embree, pybullet")
            cfg = cfg.model_copy(update={"raycast": raycast})
        if pose not in ("lidar", "wheel", "truth"):
            where = f"{config}: pose" if "pose" in taken else "--pose"
            raise ConfigError(f"{where}: {pose!r} is not one of lidar, wheel, truth")
        check_cloud_kind(cloud, f"{config}: cloud" if "cloud" in taken else "--cloud",
                         ConfigError)
        the_scene = load_scene(scene, robot_radius=cfg.robot.radius)
        the_route = load_route(route)
        with _progress("scanning") as progress:
            result = run_scan(scene=the_scene, route=the_route, config=cfg, out=out, seed=seed,
                              pose=pose, odometry=odometry, frames=frames, mcap=mcap,
                              cloud=cloud, mesh=mesh,
                              progress=progress,
                              sources={"scene": str(scene), "route": str(route)})
    print(f"{result.points} points{_left_out(result.left_out)} from {result.frames_3d} 3D and "
          f"{result.frames_2d} 2D frames, {result.path_length_m:.1f} m in "
          f"{result.sim_time_s:.1f} s simulated ({result.wall_time_s:.1f} s wall)")
    m = result.metrics
    print(f"{pose} poses: ATE {m['ate_rmse_m'] * 100:.1f} cm, RPE {m['rpe_percent']:.2f} %, "
          f"map accuracy {m.get('map_accuracy_m', float('nan')) * 100:.1f} cm, completeness "
          f"{m.get('map_completeness_5cm', float('nan')):.0%} at 5 cm "
          f"(ground truth, {result.out / 'metrics.json'})")
    print(f"PCD{_every(cloud)}: {result.out / 'scan.pcd'}")
    if mesh:
        print(f"mesh: {result.out / 'scan.ply'} ({m['mesh_faces']} faces; accuracy "
              f"{m['mesh_accuracy_m'] * 100:.1f} cm, completeness "
              f"{m['mesh_completeness_5cm']:.0%} at 5 cm)")
    if mcap:
        print(f"ROS 2 recording: {result.out / 'run.mcap'}")
    _print_replay(result.out)


def _given(ctx: typer.Context, name: str) -> bool:
    """Was option `name` (its parameter's name) given on the command line, not defaulted?"""
    return ctx.get_parameter_source(name).name != "DEFAULT"


def _left_out(count: int) -> str:
    return f" ({count} more left out: the 2D LiDAR later saw through them)" if count else ""


def _every(cloud: str) -> str:
    """What to say of a cloud kind beside the PCD's path: nothing of the default, static."""
    return " (every return)" if cloud == "every-return" else ""


def _scan_bag(bag: Path, out: Path, points_topic, scan_topic, odom_topic, cloud: str, *,
              given: dict) -> None:
    with _bad_input_is_one_line():
        from digitize.bag_scan import scan_bag
        from digitize.mapping import check_cloud_kind
        from digitize.ros import BagError

        for flag, value in given.items():
            if value is not None:
                raise BagError(f"{flag} does not go with --bag")
        if points_topic is None and scan_topic is None:
            raise BagError("--bag needs --points-topic (PointCloud2), --scan-topic (LaserScan) "
                           "or both")
        check_cloud_kind(cloud, "--cloud", BagError)
        result = scan_bag(bag=bag, points_topic=points_topic, scan_topic=scan_topic,
                          odom_topic=odom_topic, out=out, cloud=cloud)
    print(f"{result.points} points{_left_out(result.left_out)} from {result.frames} frames over "
          f"{result.duration_s:.1f} s, {result.path_length_m:.1f} m "
          f"({result.wall_time_s:.1f} s wall), in the {result.frame_id} frame")
    print(f"PCD{_every(result.cloud)}: {result.out / 'scan.pcd'}")
    _print_replay(result.out)


def _print_replay(out: Path) -> None:
    # As this command was called (`.venv/bin/mustaksheef` from `make demo`), so that it can be
    # pasted; `python -m digitize.cli` prints the installed command's name.
    called = sys.argv[0] if Path(sys.argv[0]).name == "mustaksheef" else "mustaksheef"
    print(f"replay in the browser: {shlex.quote(called)} view {shlex.quote(str(out))}")


@app.command()
def merge(
    inputs: list[Path] = typer.Argument(..., help="two or more robot maps: PCD clouds or "
                                        "2D occupancy grids (nav2 map.yaml)"),
    output: Path = typer.Option(..., "--out", "--output", "-o",
                                help="merged cloud (.pcd) or merged grid (.yaml, with its .pgm)"),
    init: Path = typer.Option(None, "--init", help="YAML of known start poses, one per input"),
    keep_initial: bool = typer.Option(False, "--keep-initial",
                                      help="with --init: known poses that pass every check are "
                                           "kept, not refined (for poses known exactly, as a "
                                           "mission's)"),
    report_path: Path = typer.Option(None, "--report", help="write the merge report (JSON)"),
    tracks: list[Path] = typer.Option(None, "--tracks",
                                      help="each robot's own track (TUM), one per input in "
                                           "order: what lay in a teammate's body when first "
                                           "seen is left out"),
    body_radius: float = typer.Option(None, "--body-radius", min=0.0,
                                      help="with --tracks: the room left out round a "
                                           "teammate's track, m (default: the JetBot's, 0.209)"),
    body_top: float = typer.Option(None, "--body-top", min=0.0,
                                   help="with --tracks: how high over the floor, m (default "
                                        "0.25)"),
):
    """Merge robot maps into the first one's frame. Exit 0: all merged; 3: some could not be."""
    import json

    with _bad_input_is_one_line():
        from digitize.atomic import check_writable, parent_folders, write_text
        from digitize.merge import MergeError, merge_maps, report
        from digitize.pcd import write_pcd

        if len(inputs) < 2:
            raise MergeError("merge needs at least two input maps")
        if keep_initial and init is None:
            raise MergeError("--keep-initial goes with --init")
        if not tracks and (body_radius is not None or body_top is not None):
            raise MergeError("--body-radius and --body-top go with --tracks")
        as_grid = output.suffix.lower() in (".yaml", ".yml")
        if not as_grid and output.suffix.lower() != ".pcd":
            raise MergeError(f"{output}: the output is a .pcd cloud or a .yaml grid")
        with parent_folders(output, report_path):
            # Both before the merge: a report it could not write had left the merged map
            # behind.
            for path in (output, output.with_suffix(".pgm") if as_grid else None, report_path):
                if path is not None:
                    check_writable(path)
            maps = [_robot_map(path) for path in inputs]
            initial = _load_poses(init, len(inputs)) if init is not None else None
            names = [str(p) for p in inputs]
            trails = _trails(tracks, inputs, maps, body_radius, body_top) if tracks else {}
            result = merge_maps(maps, initial=initial, names=names, keep_initial=keep_initial,
                                **trails)
            if as_grid:
                result.grid.cropped(margin=2).save(output.parent, stem=output.stem)
            else:
                write_pcd(output, result.points, fields=_merged_fields(result.fields, trails))
            if report_path is not None:
                write_text(report_path, json.dumps(report(result, names), indent=2) + "\n")
    unmerged = [k for k, ok in enumerate(result.merged) if not ok]
    size = f"{result.grid.count_known()} known cells" if as_grid else \
        f"{len(result.points)} points"
    left = "" if result.left_out is None else \
        f"; {sum(result.left_out)} points in the teammates' trails left out"
    print(f"merged {len(inputs) - len(unmerged)} of {len(inputs)} maps into {output} "
          f"({size}{left})")
    for k in unmerged:
        # Of its refused pairs (there is one with the first map), the one that came nearest
        # to joining it says why it did not.
        best = max((p for p in result.pairs if k in (p.i, p.j) and not p.accepted),
                   key=lambda p: p.fitness)
        print(f"not merged: {names[k]} ({best.reason})", file=sys.stderr)
    if unmerged:
        raise typer.Exit(EXIT_UNMERGED)


@app.command()
def mesh(
    source: Path = typer.Argument(..., help="a PCD cloud, or a scan's or a mission's output "
                                  "folder (its cloud and its tracks)"),
    output: Path = typer.Option(..., "--out", "--output", "-o",
                                help="the mesh: .ply, .obj, .stl, .off or .glb"),
    tracks: list[Path] = typer.Option(None, "--tracks",
                                      help="with a PCD: the sensor's track (TUM), one per robot "
                                           "of its robot field: normals face the sensor"),
    sensor_height: float = typer.Option(None, "--sensor-height",
                                        help="the 3D LiDAR above its track, m (default: the "
                                             "folder's config.yaml, else 0.25)"),
    voxel: float = typer.Option(0.03, "--voxel", help="the cloud thinned to this first, m"),
    cell: float = typer.Option(0.03, "--cell", help="the finest octree cell sought, m"),
    trim: float = typer.Option(None, "--trim", help="faces farther than this from every point "
                               "are cut, m (default: two voxels)"),
    floor_trim: float = typer.Option(0.3, "--floor-trim",
                                     help="the same within 0.3 m of the floor, where it keeps "
                                          "what Poisson closed unseen, such as a wall's foot "
                                          "behind furniture, m"),
    faces: int = typer.Option(None, "--faces", help="at most this many faces (decimated where "
                              "flat)"),
):
    """A triangle mesh of a cloud's surface (screened Poisson), for a scene's --mesh or any
    mesh tool."""
    import time

    with _bad_input_is_one_line():
        from digitize.atomic import check_writable, parent_folders
        from digitize.surface import (
            SurfaceConfig,
            mesh_format,
            read_surface_input,
            reconstruct_surface,
            write_mesh,
        )

        config = SurfaceConfig(voxel=voxel, cell=cell, trim=trim, floor_trim=floor_trim,
                               faces=faces)
        mesh_format(output)
        start = time.perf_counter()
        cloud = read_surface_input(source, tracks=tracks or (), sensor_height=sensor_height)
        with parent_folders(output):
            check_writable(output)
            surface = reconstruct_surface(cloud.points, cloud.viewpoints, config=config)
            write_mesh(output, surface)
    print(f"{output}: {len(surface.faces)} faces, {surface.area:.1f} m^2, from "
          f"{len(cloud.points)} points (normals towards {cloud.oriented_by}; octree depth "
          f"{surface.depth}) in {time.perf_counter() - start:.1f} s")


def _merged_fields(fields: dict, trails: dict) -> dict:
    """The merged cloud's fields as written: first_seen only with tracks, counting from the
    first input's first pose (without them, each cloud's counts from its own)."""
    fields = dict(fields)
    first_seen = fields.pop("first_seen", None)
    if trails and first_seen is not None:
        fields["first_seen"] = (first_seen - trails["tracks"][0].stamps[0]).astype(np.float32)
    return fields


def _trails(tracks: list[Path], inputs: list[Path], maps, radius, top) -> dict:
    """merge_maps' tracks and body from `merge --tracks`. Each cloud's first_seen counts from
    its own track's first stamp (as `scan`, `scan --bag` and `mission` write them); the tracks'
    stamps are the clock they share."""
    from dataclasses import replace

    from digitize.merge import MergeError
    from digitize.trajectory import read_tum
    from sim.config import RobotConfig

    if len(tracks) != len(inputs):
        raise MergeError(f"--tracks: {len(tracks)} given for {len(inputs)} inputs (one per "
                         "input, in their order)")
    body = RobotConfig().body()
    body = replace(body, radius=body.radius if radius is None else radius,
                   top=body.top if top is None else top)
    read = [read_tum(path) for path in tracks]
    for k, (path, track) in enumerate(zip(tracks, read, strict=True)):
        if len(track) == 0:
            raise MergeError(f"{path}: no poses")
        if maps[k].first_seen is None:
            what = "a 2D grid has no first_seen" if maps[k].grid is not None else \
                "no first_seen field"
            raise MergeError(f"{inputs[k]}: {what}, which --tracks needs (a cloud from scan, "
                             "scan --bag or mission has one)")
        maps[k].first_seen = maps[k].first_seen + track.stamps[0]   # float64 (_robot_map)
    for k, m in enumerate(maps):
        lo, hi = float(m.first_seen.min()), float(m.first_seen.max())
        if not any(j != k and t.stamps[0] <= hi and t.stamps[-1] >= lo
                   for j, t in enumerate(read)):
            # Nothing to cut is no error, but tracks on another clock than thought cut nothing.
            logging.getLogger(__name__).warning(
                "%s: no point was first seen while a teammate's track ran (its points %.1f-%.1f "
                "s, from %s's first pose); do the tracks share one clock?", inputs[k],
                lo - read[0].stamps[0], hi - read[0].stamps[0], tracks[0])
    return {"tracks": read, "body": body}


def _robot_map(path: Path):
    """An input of `merge`: a PCD cloud, or a nav2 map.yaml as a 2D map."""
    from digitize.grid import OccupancyGrid
    from digitize.merge import MergeError, RobotMap
    from digitize.pcd import read_pcd

    if path.suffix.lower() in (".yaml", ".yml"):
        return RobotMap.from_grid(OccupancyGrid.load(path))
    if path.suffix.lower() == ".tum":
        raise MergeError(f"{path}: a track is not a map; each track goes after a --tracks of "
                         "its own (--tracks A.tum --tracks B.tum)")
    cloud = read_pcd(path)
    if len(cloud) < 2:
        what = "an empty cloud" if len(cloud) == 0 else "a single point"
        raise MergeError(f"{path}: {what} cannot be merged")
    intensity, first_seen = cloud.fields.get("intensity"), cloud.fields.get("first_seen")
    return RobotMap(cloud.points, None if intensity is None else
                    np.asarray(intensity, np.float32).reshape(-1),
                    first_seen=None if first_seen is None else
                    np.asarray(first_seen, np.float64).reshape(-1))


@app.command()
def mission(
    ctx: typer.Context,
    scene: Path = typer.Option(None, "--scene",
                               help="scene YAML file (default: the one --config names)"),
    robots: int = typer.Option(3, "--robots", help="how many robots (numbered from 0)"),
    collab: bool = typer.Option(True, "--collab/--no-collab",
                                help="share maps, bids and victims, or each robot alone"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    seed: int = typer.Option(0, "--seed", min=0, help="same seed, same mission"),
    fidelity: str = typer.Option("full", "--fidelity",
                                 help="full (dual LiDAR, KISS-ICP) or fast (2D, true poses)"),
    strategy: str = typer.Option("greedy", "--strategy",
                                 help="greedy, nearest, utility, hungarian or explore_lite"),
    max_minutes: float = typer.Option(30.0, "--max-minutes", help="simulated time limit"),
    fail: list[str] = typer.Option([], "--fail",
                                   help="ROBOT@SECONDS[:camera]: kill a robot (or its camera)"),
    explore_all: bool = typer.Option(False, "--explore-all",
                                     help="keep exploring after every victim is reached"),
    cloud: str = typer.Option("static", "--cloud",
                              help="robot_<k>.pcd and merged.pcd: static (without what the 2D "
                                   "LiDAR later saw through: a teammate driving past) or "
                                   "every-return"),
    config: Path = typer.Option(None, "--config",
                                help="a mission's config.yaml, to run it again (the options "
                                     "given here win), or YAML overriding the simulation config"),
    mcap: bool = typer.Option(False, "--mcap", help="also record OUT/run.mcap (ROS 2 messages)"),
    view: bool = typer.Option(False, "--view", help="watch it live in the browser"),
    host: str = typer.Option("127.0.0.1", "--host", help="with --view: address to bind"),
    port: int = typer.Option(8080, "--port", min=0, max=65535,
                             help="with --view: port (or the next free one)"),
):
    """Search a house for its victims with 1-N robots; write OUT/summary.json, clouds, maps."""
    with _bad_input_is_one_line():
        from pydantic import ValidationError

        from sim.errors import ConfigError
        from sim.mission import Failure, MissionConfig, load_mission_file, run_mission
        from sim.scene import load_scene
        from sim.yamlio import describe, message

        given = load_mission_file(config)
        cfg = given.sim
        if scene is None:
            if given.scene is None:
                raise ConfigError("--scene is required (or a --config that names the scene, "
                                  "as a mission's config.yaml does)")
            scene = Path(given.scene)
        options = {"robots": robots, "collab": collab, "seed": seed, "fidelity": fidelity,
                   "strategy": strategy, "max_minutes": max_minutes, "explore_all": explore_all,
                   "cloud": cloud, "failures": [Failure.parse(f) for f in fail]}
        # The file's mission fields over the options' defaults, the options given over both.
        flags = {"failures": "fail"}
        typed = {k for k in options if _given(ctx, flags.get(k, k))}
        fields = {**options, **given.mission, **{k: options[k] for k in typed}}
        try:
            plan = MissionConfig.model_validate(fields)
        except ValidationError as exc:
            error = exc.errors()[0]
            if error["loc"][0] not in typed and error["loc"][0] in given.mission:
                raise ConfigError(f"{config}: {describe(exc, 'mission')}") from None
            flag = "--" + flags.get(str(error["loc"][0]), str(error["loc"][0])).replace("_", "-")
            raise ConfigError(f"{flag}: {message(exc)}") from None
        for flag in ("host", "port"):
            if not view and _given(ctx, flag):
                raise ConfigError(f"--{flag} goes with --view")
        the_scene = load_scene(scene, robot_radius=cfg.robot.radius)
        watch = server = None
        if view:
            from viewer import LiveView

            server = _start_viewer(host, port)
            watch = LiveView(server, robots)
            watch.scene.show_house(*_house(the_scene))
        with _scene_named(scene), _mission_progress() as progress:
            result = run_mission(scene=the_scene, mission=plan, sim=cfg, out=out,
                                 progress=progress, mcap=mcap, watch=watch,
                                 sources={"scene": str(scene)})
    _print_summary(result)
    if server is not None:
        print(f"viewer: {watch.updates} updates, {watch.seconds:.1f} s of "
              f"{result.summary['wall_time_s']:.1f} s; still serving the end of the mission "
              "(Ctrl-C to stop)")
        _serve_until_interrupted(server)


@app.command("scene")
def make_scene(
    ctx: typer.Context,
    out: Path = typer.Option(..., "--out", help="the scene file to write (YAML)"),
    map_file: Path = typer.Option(None, "--map",
                                  help="a nav2 map.yaml: its walls, victims placed, starts chosen"),
    mesh_file: Path = typer.Option(None, "--mesh",
                                   help="a triangle mesh (OBJ, STL, PLY, glTF...): its walls, "
                                        "victims placed, starts chosen"),
    up: str = typer.Option("z", "--up", help="with --mesh: the file's up axis, z or y (glTF)"),
    scale: float = typer.Option(1.0, "--scale",
                                help="with --mesh: to metres (a file in mm: 0.001)"),
    generated: bool = typer.Option(False, "--generated", help="a generated house for --seed"),
    seed: int = typer.Option(0, "--seed", min=0, help="same seed, same scene"),
    victims: int = typer.Option(2, "--victims", min=0, help="how many victims"),
    robots: int = typer.Option(3, "--robots", min=1, help="how many start poses"),
    start: str = typer.Option(None, "--start",
                              help="with --map or --mesh: robot 0's X,Y[,YAW] (default: the "
                                   "free floor nearest the map's or mesh's origin)"),
    access_point: str = typer.Option(None, "--access-point",
                                     help="with --map or --mesh: X,Y (default: robot 0's "
                                          "start)"),
    width: float = typer.Option(None, "--width", help="with --generated: m (default ~12)"),
    depth: float = typer.Option(None, "--depth", help="with --generated: m (default ~9)"),
    name: str = typer.Option(None, "--name", help="the scene's name"),
    wall_height: float = typer.Option(1.2, "--wall-height",
                                      help="with --map or --mesh: m (with --mesh: what stands "
                                           "lower is the floor plan)"),
    apart: float = typer.Option(None, "--apart",
                                help="with --map or --mesh: victims this far from every start "
                                     "and from each other, m (default 2)"),
):
    """Write a scene file (and a picture of it): a building's occupancy map or triangle mesh
    with victims and starts, or a generated house, to run with mission, scan and cases, and to
    edit."""
    with _bad_input_is_one_line():
        from digitize.atomic import parent_folders
        from sim.authoring import generated_scene, map_scene, mesh_scene, write_scene
        from sim.errors import ConfigError

        if [map_file is not None, mesh_file is not None, generated].count(True) != 1:
            raise ConfigError("give one of --map MAP.yaml, --mesh FILE and --generated")
        kind = "--generated" if generated else "--map" if map_file is not None else "--mesh"
        building = ("--map", "--mesh")
        goes_with = {"width": ("--generated",), "depth": ("--generated",), "up": ("--mesh",),
                     "scale": ("--mesh",), "start": building, "access_point": building,
                     "apart": building, "wall_height": building}
        for param, kinds in goes_with.items():
            if _given(ctx, param) and kind not in kinds:
                flag = "--" + param.replace("_", "-")
                raise ConfigError(f"{flag} goes with {' or '.join(kinds)}")
        for flag, value in (("--wall-height", wall_height), ("--apart", apart),
                            ("--scale", scale)):
            if value is not None and not (0 < value < float("inf")):   # NaN too
                raise ConfigError(f"{flag} must be above 0 (and finite)")
        if up not in ("z", "y"):
            raise ConfigError(f"--up: {up!r} is not one of z, y")
        placing = dict(victims=victims, robots=robots,
                       start=_numbers("--start", start, (2, 3)),
                       access_point=_numbers("--access-point", access_point, (2,)),
                       seed=seed, name=name, wall_height=wall_height,
                       apart=2.0 if apart is None else apart)
        if kind == "--generated":
            doc = generated_scene(seed, width=width, depth=depth, victims=victims,
                                  robots=robots, name=name)
        elif kind == "--map":
            doc = map_scene(map_file, out, **placing)
        else:
            doc = mesh_scene(mesh_file, out, up=up, scale=scale, **placing)
        with parent_folders(out):
            write_scene(out, doc, made_by="mustaksheef " + " ".join(sys.argv[1:]), picture=True)
    v, r = len(doc["victims"]), len(doc["robots"])
    print(f"{out}: {doc['name']}, {v} victim{'s' * (v != 1)}, {r} start pose{'s' * (r != 1)} "
          f"(picture: {out.with_suffix('.png')}); run it with: mustaksheef mission "
          f"--scene {out} --out DIR")


def _numbers(flag: str, text: str | None, counts: tuple[int, ...]) -> tuple[float, ...] | None:
    """`text` as comma-separated finite numbers, as many as one of `counts`; None for None."""
    from sim.errors import ConfigError

    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in counts or not all(np.isfinite(values)):
        shape = " or ".join(("X,Y", "X,Y,YAW")[n - 2] for n in counts)
        raise ConfigError(f"{flag}: expected {shape} (finite numbers), got {text!r}")
    return values


@app.command()
def view(
    run: Path = typer.Argument(..., help="a mission's or a scan's output folder, a PCD file "
                               "(a merged cloud: one cloud per robot) or a mesh (PLY, OBJ, "
                               "STL, OFF, glTF)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to bind (0.0.0.0: all)"),
    port: int = typer.Option(8080, "--port", min=0, max=65535,
                             help="port (or the next free one)"),
    scene: Path = typer.Option(None, "--scene",
                               help="a scene YAML: its walls and furniture drawn faintly "
                                    "(ground truth, in the world frame of mission and scan)"),
):
    """Replay a recorded mission or scan, or show a PCD file or a mesh, in the browser, with
    play/pause and a time slider."""
    with _bad_input_is_one_line():
        from viewer import load_run, play

        recording = load_run(run)
        house = _house(scene) if scene is not None else None
        server = _start_viewer(host, port)
        player = play(server, recording)
        if house is not None:
            player.scene.show_house(*house)
    _serve_until_interrupted(server)


def _house(scene) -> tuple[np.ndarray, np.ndarray]:
    """The walls' and furniture's triangles of a scene (a file, or a Scene), in the world
    frame: what the viewer draws under its clouds."""
    from sim.scene import MATERIALS, load_scene, scene_mesh

    if isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    mesh = scene_mesh(scene, include_floor=False)
    keep = np.isin(mesh.face_attributes["material"],
                   [MATERIALS.index("wall"), MATERIALS.index("furniture")])
    return np.asarray(mesh.vertices), np.asarray(mesh.faces[keep])


def _start_viewer(host: str, port: int):
    from viewer import start_server

    server, url = start_server(host=host, port=port)
    print(f"Viewer at {url}", flush=True)
    return server


def _serve_until_interrupted(server) -> None:
    import time

    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


@app.command()
def cases(
    out: Path = typer.Option(..., "--out", help="output folder (resumes what is there)"),
    experiments: int = typer.Option(3, "--experiments", help="experiments (disjoint seeds)"),
    trials: int = typer.Option(10, "--trials", help="trials per experiment"),
    fidelity: str = typer.Option("fast", "--fidelity", help="fast or full"),
    scene: Path = typer.Option(None, "--scene",
                               help="scene YAML, victims placed by each trial's seed "
                                    "(default: the default house)"),
    generated: bool = typer.Option(False, "--generated", help="a generated house per seed"),
    strategies: str = typer.Option("greedy", "--strategies",
                                   help="comma-separated; the first runs Cases I-V"),
    max_robots: int = typer.Option(3, "--max-robots", help="extended sweep: teams up to N"),
    max_minutes: float = typer.Option(30.0, "--max-minutes", help="simulated limit per mission"),
    workers: int = typer.Option(None, "--workers", help="local processes (default: cores)"),
    ray: str = typer.Option(None, "--ray",
                            help="run on Ray: --ray (a local Ray) or --ray ADDRESS (a cluster)"),
):
    """The paper's Cases I-V: trials.csv, tables.md and plots in OUT."""
    with _bad_input_is_one_line():
        from sim.cases import Situation, plan, run_sweep
        from sim.cases_report import write_report
        from sim.errors import ConfigError

        the_scene = _sweep_scene(fidelity, scene, generated, workers)
        if not max_minutes > 0:   # NaN too
            raise ConfigError("--max-minutes must be above 0")
        chosen = [s.strip() for s in strategies.split(",") if s.strip()]
        jobs = plan(experiments=experiments, trials=trials, strategies=chosen,
                    max_robots=max_robots)
        situation = Situation(scene=the_scene, fidelity=fidelity, max_minutes=max_minutes)
        with _scene_named(the_scene), _count_progress("missions") as progress:
            rows = run_sweep(jobs, situation, out, workers=workers, use_ray=ray is not None,
                             ray_address=None if ray in (None, "local") else ray,
                             progress=progress)
        files = write_report(rows, out, main_strategy=chosen[0],
                             command="mustaksheef " + " ".join(sys.argv[1:]))
    print(f"{len(rows)} missions ({sum(r['all_reached'] for r in rows)} reached every victim)")
    print(f"trials: {out / 'trials.csv'}; tables: {files[0]}; plots: "
          + ", ".join(p.name for p in files[1:]))


@app.command("tune-weights")
def tune_weights(
    out: Path = typer.Option(..., "--out", help="output folder: weights.yaml"),
    train: int = typer.Option(6, "--train", help="training seeds"),
    test: int = typer.Option(6, "--test", help="held-out seeds"),
    particles: int = typer.Option(8, "--particles", help="swarm size"),
    iterations: int = typer.Option(5, "--iterations", help="swarm moves"),
    fidelity: str = typer.Option("fast", "--fidelity", help="fast or full"),
    scene: Path = typer.Option(None, "--scene",
                               help="scene YAML, victims placed by each seed (default: the "
                                    "default house)"),
    generated: bool = typer.Option(False, "--generated", help="a generated house per seed"),
    workers: int = typer.Option(None, "--workers", help="local processes (default: cores)"),
    seed: int = typer.Option(0, "--seed", min=0, help="the swarm's seed"),
    uneven: bool = typer.Option(True, "--uneven/--even",
                                help="robots of unequal charge and cameras (the weights only "
                                     "matter when robots differ)"),
):
    """Tune the cost weights k1..k4 by particle swarm (3 collaborating robots)."""
    import yaml

    with _bad_input_is_one_line():
        from digitize.atomic import ensure_output_dir, write_text
        from sim.cases import SEEDS_PER_EXPERIMENT, Situation
        from sim.errors import ConfigError
        from sim.tuning import tune_weights as tune

        the_scene = _sweep_scene(fidelity, scene, generated, workers)
        if train < 1 or test < 1:
            raise ConfigError("--train and --test must be at least 1")
        if particles < 2 or iterations < 1:   # before the folder: it had been left, empty
            raise ConfigError("--particles must be at least 2 and --iterations at least 1")
        out = ensure_output_dir(out)
        # Seeds of their own, apart from the Cases experiments' (which start at 1000).
        base = 100 * SEEDS_PER_EXPERIMENT
        train_seeds = list(range(base, base + train))
        test_seeds = list(range(base + 500, base + 500 + test))
        with _scene_named(the_scene), _count_progress("missions") as progress:
            result = tune(situation=Situation(scene=the_scene, fidelity=fidelity,
                                              uneven=uneven),
                          train_seeds=train_seeds, test_seeds=test_seeds, particles=particles,
                          iterations=iterations, workers=workers, seed=seed,
                          progress=progress)
        doc = {"weights": dict(zip(("k1", "k2", "k3", "k4"), result.weights, strict=True)),
               "train": {"seeds": train_seeds, "tuned_minutes": round(result.train_minutes, 4),
                         "equal_weights_minutes": round(result.default_train_minutes, 4)},
               "held_out": {"seeds": test_seeds, "tuned_minutes": round(result.test_minutes, 4),
                            "equal_weights_minutes": round(result.default_test_minutes, 4)},
               "swarm": {"particles": particles, "iterations": iterations, "seed": seed,
                         "best_after_each_iteration": [round(h, 4) for h in result.history]},
               "missions": result.missions, "fidelity": fidelity, "uneven": uneven,
               "scene": the_scene or "generated",
               "command": "mustaksheef " + " ".join(sys.argv[1:])}
        write_text(out / "weights.yaml", yaml.safe_dump(doc, sort_keys=False))
    k = ", ".join(f"{v:.3f}" for v in result.weights)
    print(f"tuned k1..k4 = {k} after {result.missions} missions")
    print(f"mean max duration, training seeds: {result.train_minutes:.3f} min (equal weights "
          f"{result.default_train_minutes:.3f}); held out: {result.test_minutes:.3f} min "
          f"(equal weights {result.default_test_minutes:.3f})")
    print(f"weights: {out / 'weights.yaml'}")


def _sweep_scene(fidelity: str, scene: Path | None, generated: bool, workers: int | None
                 ) -> str | None:
    """The checked options of a sweep; the scene file, or None for generated houses."""
    from sim.errors import ConfigError

    if fidelity not in ("full", "fast"):
        raise ConfigError(f"--fidelity: {fidelity!r} is not one of full, fast")
    if generated and scene is not None:
        raise ConfigError("--scene and --generated exclude each other")
    if workers is not None and workers < 1:
        raise ConfigError("--workers must be at least 1")
    if generated:
        return None
    path = scene or DEFAULT_SCENE
    if not path.is_file():
        raise ConfigError(f"--scene {path}: no such file")
    from sim.errors import SceneError
    from sim.scene import load_scene

    if not load_scene(path).victims:   # read here, so nothing is written for a bad one
        raise SceneError(f"{path}: victims: none; each trial places as many as the scene "
                         "has, at random, so give it at least one")
    return str(path)


@contextlib.contextmanager
def _count_progress(what: str):
    """A bar over a count of finished items, on a terminal; nothing otherwise."""
    if not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(what, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def _print_summary(result) -> None:
    from rich.console import Console
    from rich.table import Table

    s = result.summary
    table = Table(title=f"{s['scene']}: {s['robots']} robot(s), "
                  f"{'collaborating' if s['collab'] else 'alone'}, {s['fidelity']} fidelity")
    for column in ("victim", "found at", "reached at", "by", "detected at", "error"):
        table.add_column(column)
    for k, v in enumerate(s["victims"]):
        table.add_row(str(k), _seconds(v["found_time_s"]), _seconds(v["time_s"]),
                      "-" if v["robot"] is None else f"robot_{v['robot']}",
                      "-" if v["position"] is None else
                      f"({v['position'][0]:.2f}, {v['position'][1]:.2f})",
                      "-" if v["error_m"] is None else f"{v['error_m'] * 100:.0f} cm")
    console = Console()
    console.print(table)
    print(f"ended: {s['ended_because']} after {s['sim_time_s']:.1f} s simulated "
          f"({s['wall_time_s']:.1f} s wall, {s['real_time_factor']:.2f}x real time)")
    print(f"max duration {_seconds(s['max_duration_s'])}, coverage {s['coverage']:.1%} "
          f"(looked at by a camera {s['camera_coverage']:.1%}), "
          f"T90 {_seconds(s['t90_s'])}, overlap rate {s['overlap_rate']:.2f}, paths "
          + ", ".join(f"{m:.1f} m" for m in s["path_length_m"]))
    m = s["messages"]
    print(f"radio: {m['sent']} sent, {m['delivered']} delivered, {m['lost']} lost, "
          f"{m['in_flight']} in flight at the end")
    print(f"PCD{_every(s['cloud'])}: {result.out / 'merged.pcd'} and robot_<k>.pcd; pictures: "
          f"{result.out / 'partition.png'}, {result.out / 'map.pgm'}; "
          f"summary: {result.out / 'summary.json'}")
    if (result.out / "run.mcap") in result.files:
        print(f"ROS 2 recording: {result.out / 'run.mcap'}")
    _print_replay(result.out)


def _seconds(value) -> str:
    return "-" if value is None else f"{value:.1f} s"


@contextlib.contextmanager
def _mission_progress():
    """Simulated time, coverage and victims reached, on a terminal; nothing otherwise."""
    if not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("mission"), BarColumn(), TextColumn("{task.fields[state]}"),
               TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("mission", total=1.0, state="")

        def update(state: dict) -> None:
            bar.update(task, completed=state["sim_time_s"] / state["max_time_s"],
                       state=f"{state['sim_time_s']:.0f} s simulated, coverage "
                             f"{state['coverage']:.0%}, victims {state['victims_reached']}/"
                             f"{state['victims']}")

        yield update


def _load_poses(path: Path, count: int) -> list:
    """poses.yaml: a list with one entry per input: [x, y, yaw], a 4x4 matrix, or null."""
    from digitize.merge import MergeError, rigid
    from digitize.trajectory import planar_matrix
    from digitize.yamlio import load_yaml

    raw = load_yaml(path, MergeError)
    poses = raw.get("poses") if isinstance(raw, dict) else raw
    if not isinstance(poses, list) or len(poses) != count:
        raise MergeError(f"{path}: poses: expected a list of {count} poses (one per input)")
    out = []
    for k, pose in enumerate(poses):
        try:
            if pose is None:
                out.append(None)
                continue
            m = np.asarray(pose, dtype=np.float64)
            if m.shape == (3,):
                out.append(planar_matrix(*m))
            elif m.shape == (4, 4):
                out.append(m)
            else:
                raise ValueError
            if not np.isfinite(out[-1]).all():
                raise ValueError
        except (ValueError, TypeError):
            raise MergeError(f"{path}: poses[{k}]: expected [x, y, yaw], a 4x4 matrix or "
                             "null") from None
        if out[-1] is not None and not rigid(out[-1]):
            raise MergeError(f"{path}: poses[{k}]: not a rigid pose (a rotation, orthonormal "
                             "with determinant 1, and a translation; bottom row 0 0 0 1)")
    return out


@contextlib.contextmanager
def _progress(what: str):
    """A progress bar over simulated time on a terminal; nothing otherwise."""
    if not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn(f"{what}"), BarColumn(), TextColumn("{task.fields[sim]} simulated"),
               TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(what, total=1.0, sim="0.0 s")

        def update(sim_time: float, expected: float) -> None:
            bar.update(task, completed=min(sim_time / max(expected, 1e-9), 1.0),
                       sim=f"{sim_time:.1f} s")

        yield update


_ABORT = getattr(_click, "Abort", KeyboardInterrupt)   # typer's own click has no Abort


def _optional_values(argv: list[str]) -> list[str]:
    """`--ray` may come without its ADDRESS (a local Ray): click options cannot, so it gets
    `local` here."""
    out = []
    for k, arg in enumerate(argv):
        out.append(arg)
        if arg == "--ray" and (k + 1 == len(argv) or argv[k + 1].startswith("-")):
            out.append("local")
    return out


def main() -> None:
    """Entry point: usage errors too are one line and exit code 2."""
    try:
        code = app(args=_optional_values(sys.argv[1:]), standalone_mode=False)
    except _NO_ARGS_IS_HELP as exc:
        print(exc.format_message())
        code = 0
    except _click.UsageError as exc:
        print(f"mustaksheef: {exc.format_message()}", file=sys.stderr)
        code = EXIT_BAD_INPUT
    except (_ABORT, KeyboardInterrupt):
        print("mustaksheef: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
