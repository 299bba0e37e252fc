"""The `mustaksheef` command. Each command validates its input, then calls one library function.

Bad input gets one line on stderr and exit code 2; heavy libraries are imported inside commands.
"""

from __future__ import annotations

import contextlib
import logging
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


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="log what happens")):
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


@app.command()
def scan(
    scene: Path = typer.Option(..., "--scene", help="scene YAML file"),
    route: Path = typer.Option(..., "--route", help="route YAML file (speed, waypoints)"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    seed: int = typer.Option(0, "--seed", help="noise seed: same seed, same frames"),
    frames: bool = typer.Option(False, "--frames", help="also write each 3D frame to OUT/frames/"),
    config: Path = typer.Option(None, "--config", help="YAML overriding the simulation config"),
    raycast: str = typer.Option(None, "--raycast", help="ray-cast backend: embree or pybullet"),
    pose: str = typer.Option("lidar", "--pose",
                             help="poses the map is built at: lidar (odometry), wheel or truth"),
):
    """Drive one robot along a route; write OUT/scan.pcd, trajectories, map and metrics."""
    with _bad_input_is_one_line():
        from sim.config import load_config
        from sim.errors import ConfigError
        from sim.route import load_route
        from sim.scan import run_scan
        from sim.scene import load_scene

        cfg = load_config(config)
        if raycast is not None:
            if raycast not in ("embree", "pybullet"):
                raise ConfigError(f"--raycast: {raycast!r} is not one of embree, pybullet")
            cfg = cfg.model_copy(update={"raycast": raycast})
        if pose not in ("lidar", "wheel", "truth"):
            raise ConfigError(f"--pose: {pose!r} is not one of lidar, wheel, truth")
        the_scene = load_scene(scene, robot_radius=cfg.robot.radius)
        the_route = load_route(route)
        with _progress("scanning") as progress:
            result = run_scan(scene=the_scene, route=the_route, config=cfg, out=out, seed=seed,
                              pose=pose, frames=frames, progress=progress,
                              sources={"scene": str(scene), "route": str(route)})
    print(f"{result.points} points from {result.frames_3d} 3D and {result.frames_2d} 2D frames, "
          f"{result.path_length_m:.1f} m in {result.sim_time_s:.1f} s simulated "
          f"({result.wall_time_s:.1f} s wall)")
    m = result.metrics
    print(f"{pose} poses: ATE {m['ate_rmse_m'] * 100:.1f} cm, RPE {m['rpe_percent']:.2f} %, "
          f"map accuracy {m.get('map_accuracy_m', float('nan')) * 100:.1f} cm, completeness "
          f"{m.get('map_completeness_5cm', float('nan')):.0%} at 5 cm "
          f"(ground truth, {result.out / 'metrics.json'})")
    print(f"PCD: {result.out / 'scan.pcd'}")


@app.command()
def merge(
    inputs: list[Path] = typer.Argument(..., help="two or more robot maps (PCD)"),
    output: Path = typer.Option(..., "--output", "-o", help="merged cloud (PCD)"),
    init: Path = typer.Option(None, "--init", help="YAML of known start poses, one per input"),
    report_path: Path = typer.Option(None, "--report", help="write the merge report (JSON)"),
):
    """Merge robot maps into the first one's frame. Exit 0: all merged; 3: some could not be."""
    import json

    with _bad_input_is_one_line():
        from digitize.atomic import write_text
        from digitize.merge import MergeError, RobotMap, merge_maps, report
        from digitize.pcd import read_pcd, write_pcd

        if len(inputs) < 2:
            raise MergeError("merge needs at least two input PCD files")
        maps = []
        for path in inputs:
            cloud = read_pcd(path)
            if len(cloud) < 2:
                what = "an empty cloud" if len(cloud) == 0 else "a single point"
                raise MergeError(f"{path}: {what} cannot be merged")
            intensity = cloud.fields.get("intensity")
            maps.append(RobotMap(cloud.points, None if intensity is None else
                                 np.asarray(intensity, np.float32).reshape(-1)))
        initial = _load_poses(init, len(inputs)) if init is not None else None
        names = [str(p) for p in inputs]
        result = merge_maps(maps, initial=initial, names=names)
        write_pcd(output, result.points, fields=result.fields)
        if report_path is not None:
            write_text(report_path, json.dumps(report(result, names), indent=2) + "\n")
    unmerged = [n for n, ok in zip(names, result.merged, strict=True) if not ok]
    print(f"merged {len(inputs) - len(unmerged)} of {len(inputs)} maps into {output} "
          f"({len(result.points)} points)")
    if unmerged:
        print("not merged (no evidence of overlap): " + ", ".join(unmerged), file=sys.stderr)
        raise typer.Exit(EXIT_UNMERGED)


@app.command()
def mission(
    scene: Path = typer.Option(..., "--scene", help="scene YAML file"),
    robots: int = typer.Option(3, "--robots", help="how many robots (numbered from 0)"),
    collab: bool = typer.Option(True, "--collab/--no-collab",
                                help="share maps, bids and victims, or each robot alone"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    seed: int = typer.Option(0, "--seed", help="same seed, same mission"),
    fidelity: str = typer.Option("full", "--fidelity",
                                 help="full (dual LiDAR, KISS-ICP) or fast (2D, true poses)"),
    strategy: str = typer.Option("greedy", "--strategy",
                                 help="greedy, nearest, utility, hungarian or explore_lite"),
    max_minutes: float = typer.Option(30.0, "--max-minutes", help="simulated time limit"),
    fail: list[str] = typer.Option([], "--fail",
                                   help="ROBOT@SECONDS[:camera]: kill a robot (or its camera)"),
    explore_all: bool = typer.Option(False, "--explore-all",
                                     help="keep exploring after every victim is reached"),
    config: Path = typer.Option(None, "--config", help="YAML overriding the simulation config"),
):
    """Search a house for its victims with 1-N robots; write OUT/summary.json, clouds, maps."""
    with _bad_input_is_one_line():
        from pydantic import ValidationError

        from sim.config import load_config
        from sim.errors import ConfigError
        from sim.mission import Failure, MissionConfig, run_mission
        from sim.scene import load_scene

        cfg = load_config(config)
        failures = [Failure.parse(f) for f in fail]
        try:
            plan = MissionConfig(robots=robots, collab=collab, seed=seed, fidelity=fidelity,
                                 strategy=strategy, max_minutes=max_minutes,
                                 explore_all=explore_all, failures=failures)
        except ValidationError as exc:
            error = exc.errors()[0]
            flag = "--" + str(error["loc"][0]).replace("_", "-")
            raise ConfigError(f"{flag}: {error['msg']}") from None
        the_scene = load_scene(scene, robot_radius=cfg.robot.radius)
        with _mission_progress() as progress:
            result = run_mission(scene=the_scene, mission=plan, sim=cfg, out=out,
                                 progress=progress, sources={"scene": str(scene)})
    _print_summary(result)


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
    print(f"max duration {_seconds(s['max_duration_s'])}, coverage {s['coverage']:.1%}, "
          f"T90 {_seconds(s['t90_s'])}, overlap rate {s['overlap_rate']:.2f}, paths "
          + ", ".join(f"{m:.1f} m" for m in s["path_length_m"]))
    m = s["messages"]
    print(f"radio: {m['sent']} sent, {m['delivered']} delivered, {m['lost']} lost")
    print(f"PCD: {result.out / 'merged.pcd'} and robot_<k>.pcd; pictures: "
          f"{result.out / 'partition.png'}, {result.out / 'map.pgm'}; "
          f"summary: {result.out / 'summary.json'}")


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
    from digitize.merge import MergeError
    from digitize.trajectory import planar_matrix
    from sim.yamlio import load_yaml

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


def main() -> None:
    """Entry point: usage errors too are one line and exit code 2."""
    try:
        code = app(standalone_mode=False)
    except _NO_ARGS_IS_HELP as exc:
        print(exc.format_message())
        code = 0
    except _click.UsageError as exc:
        print(f"mustaksheef: {exc.format_message()}", file=sys.stderr)
        code = EXIT_BAD_INPUT
    except _click.Abort:
        print("mustaksheef: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
