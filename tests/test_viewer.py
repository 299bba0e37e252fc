"""The web viewer: a recorded run replayed and loaded in headless Chromium (Debian's `chromium`
and `chromium-driver`, driven by Selenium), and a live mission feeding it."""

import json
import os
import shutil
import socket
import time

import numpy as np
import pytest

from sim.config import SimConfig
from sim.mission import MissionConfig, run_mission
from sim.scene import Victim
from tests.helpers import box_room

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short recorded mission: two robots, one victim, a small room."""
    out = tmp_path_factory.mktemp("run")
    scene = box_room(6, 4, robots=[(1.0, 1.0, 0.0), (1.0, 2.5, 0.0)],
                     victims=[Victim(position=(4.5, 3.0), yaw=0.0)])
    result = run_mission(scene=scene, mission=MissionConfig(robots=2, fidelity="fast", seed=1),
                         sim=SimConfig(), out=out)
    assert result.summary["ended_because"] == "all_victims_reached"
    return out


@pytest.fixture(scope="module")
def scan_run(tmp_path_factory):
    """A short recorded scan: 2.7 m through a small room."""
    from sim.route import Route
    from sim.scan import run_scan

    out = tmp_path_factory.mktemp("scan")
    run_scan(scene=box_room(robots=[(1.0, 1.5, 0.0)]), config=SimConfig(), out=out,
             route=Route(speed=0.25, waypoints=[(1.0, 1.5), (3.0, 1.5), (3.0, 2.2)]))
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server():
    from viewer import start_server

    srv, url = start_server(port=free_port())
    yield srv, url
    srv.stop()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if CHROMIUM is None or DRIVER is None:
        pytest.skip("no Chromium here: apt-get install chromium chromium-driver (.ci/run does)")
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--window-size=1280,800", "--enable-unsafe-swiftshader"):
        options.add_argument(arg)
    # Chromium leaves its singleton socket's folder in TMPDIR when it quits: keep it in pytest's
    # own temporary folders, not in /tmp.
    env = {**os.environ, "TMPDIR": str(tmp_path_factory.mktemp("chromium"))}
    driver = webdriver.Chrome(service=Service(DRIVER, env=env), options=options)
    yield driver
    driver.quit()


def scene_nodes(driver, wanted, timeout=60.0) -> set[str]:
    """The scene tree as the page has it (viser marks each row with data-scene-node)."""
    from selenium.webdriver.common.by import By

    deadline = time.monotonic() + timeout
    nodes: set[str] = set()
    while time.monotonic() < deadline:
        nodes = {e.get_attribute("data-scene-node")
                 for e in driver.find_elements(By.CSS_SELECTOR, "[data-scene-node]")}
        if wanted <= nodes:
            break
        time.sleep(0.25)
    return nodes


def expand(driver, node: str) -> None:
    from selenium.webdriver.common.by import By

    row = driver.find_element(By.CSS_SELECTOR, f'[data-scene-node="{node}"]')
    driver.execute_script("arguments[0].click();", row)   # the tree sits in a folded panel


def test_a_recorded_run_loads_in_the_browser_with_a_node_per_robot(run, server, browser,
                                                                   tmp_path):
    import cv2

    from digitize.cli import _house
    from viewer import Replay, load_run

    srv, url = server
    replay = Replay(srv, load_run(run))
    vertices, faces = _house(box_room(6, 4))     # view --scene: the scene's walls, faintly
    assert len(faces) == 4 * 12                  # four walls, no floor
    replay.scene.show_house(vertices, faces)
    browser.get(url)
    top = {"/robot_0", "/robot_1", "/grid", "/victims", "/house"}
    assert top <= scene_nodes(browser, top)
    for k in (0, 1):
        expand(browser, f"/robot_{k}")
    per_robot = {f"/robot_{k}/{part}" for k in (0, 1) for part in ("cloud", "body",
                                                                    "trajectory")}
    assert per_robot <= scene_nodes(browser, per_robot)
    expand(browser, "/victims")
    assert "/victims/victim_0" in scene_nodes(browser, {"/victims/victim_0"})
    time.sleep(1.0)                       # let the canvas draw what it has
    shot = tmp_path / "page.png"
    browser.save_screenshot(str(shot))
    image = cv2.imread(str(shot))
    # Not blank: the map and clouds put many colours on the page.
    assert image.std() > 20 and len(np.unique(image.reshape(-1, 3), axis=0)) > 200
    # The slider takes the scene back in time: fewer points at the start than at the end.
    end = len(replay.scene._clouds[0].points)
    replay.show(2.0)
    assert len(replay.scene._clouds[0].points) < end
    # The panel says which run it is, above the time.
    assert replay.scene._status.content.startswith("**box: 2 robot(s), replay**  \n"
                                                   "**sim time** 2.0 s")


def test_the_grid_is_drawn_the_way_round_the_world_is(server, browser, tmp_path):
    # A grid unknown but for one wall block in its north-east corner (high x, high y), in the
    # viewer's own framing (from above and the south): the block shows in the top right of
    # the grid's plane. The grid used to be drawn mirrored north to south, under clouds that
    # were not.
    import cv2

    from digitize.grid import OccupancyGrid
    from viewer import MissionScene

    srv, url = server
    data = np.full((60, 90), -1, np.int8)          # 4.5 m x 3 m at 5 cm
    data[38:56, 60:86] = 100
    MissionScene(srv, 0).update_grid(OccupancyGrid(data, 0.05, (0.0, 0.0)), {})
    browser.get(url)
    assert "/grid" in scene_nodes(browser, {"/grid"})
    time.sleep(1.5)                                # let the canvas draw it
    shot = tmp_path / "grid.png"
    browser.save_screenshot(str(shot))
    image = cv2.imread(str(shot)).astype(int)
    h, w = image.shape[:2]
    middle = image[h // 5:, w // 4:3 * w // 4]     # clear of the panel, the toast, the axes
    grey = (np.abs(middle - 160) < 15).all(axis=2)
    dark = (middle < 60).all(axis=2)
    assert grey.sum() > 1000 and dark.sum() > 100
    gy, gx = np.nonzero(grey)
    dy, dx = np.nonzero(dark)
    assert dx.mean() > (gx.min() + gx.max()) / 2   # east: right
    assert dy.mean() < (gy.min() + gy.max()) / 2   # north: up the screen


def test_a_recorded_scan_replays_its_cloud_trajectories_map_and_metrics(scan_run, server):
    from digitize.trajectory import Trajectory
    from viewer import RunError, ScanRecording, ScanReplay, load_run, play

    srv, _ = server
    recording = load_run(scan_run)
    assert isinstance(recording, ScanRecording) and recording.grid is not None
    replay = play(srv, recording)
    assert isinstance(replay, ScanReplay)
    end = len(replay.scene._clouds[0].points)
    assert end == len(recording.cloud.points)
    status = replay.scene._status.content
    assert status.startswith(f"**{scan_run.name}: scan, replay**  \n**time** ")
    assert "**ATE**" in status and "**map accuracy**" in status
    assert f"{recording.duration:.1f} s of {recording.duration:.1f} s" in status
    assert "/robot_0/truth" in replay.scene._nodes and "/robot_0/trajectory" in replay.scene._nodes
    # Halfway: fewer points, the robot where its estimate had it then.
    half = recording.duration / 2
    replay.show(half)
    assert 0 < len(replay.scene._clouds[0].points) < end
    i = int(np.searchsorted(recording.estimate.stamps, half, side="right")) - 1
    assert np.allclose(replay.scene._bodies[0].position[:2], recording.estimate.poses[i, :2, 3])
    # A bag's poses carry its robot's clock (first_seen counts from the first pose): the
    # replay's time runs from the first pose.
    late = ScanRecording(recording.folder, recording.cloud,
                         Trajectory(recording.estimate.stamps + 1.7e9, recording.estimate.poses),
                         None, None, {})
    assert late.duration == pytest.approx(recording.duration)
    at_half = (len(replay.scene._clouds[0].points), replay.scene._bodies[0].position)
    shifted = ScanReplay(srv, late)
    shifted.show(half)
    assert len(shifted.scene._clouds[0].points) == at_half[0]
    assert np.allclose(shifted.scene._bodies[0].position, at_half[1])
    # A scan folder without its trajectory is refused, naming what is missing.
    (scan_run / "trajectory_est.tum").rename(scan_run / "moved.tum")
    try:
        with pytest.raises(RunError, match="scan.pcd without trajectory_est.tum"):
            load_run(scan_run)
    finally:
        (scan_run / "moved.tum").rename(scan_run / "trajectory_est.tum")


def test_a_pcd_file_alone_shows_each_robot_s_cloud_as_first_seen(run, server, tmp_path):
    """A merged cloud (the mission's merged.pcd, or what `mustaksheef merge` writes): one cloud
    per robot its `robot` field names, growing by first_seen; a cloud without those fields is
    one robot's, shown whole."""
    from digitize.pcd import read_pcd, write_pcd
    from viewer import CloudRecording, CloudReplay, RunError, load_run, play

    srv, _ = server
    merged = read_pcd(run / "merged.pcd")
    whose = merged.fields["robot"]
    recording = load_run(run / "merged.pcd")
    assert isinstance(recording, CloudRecording)
    assert {k: len(c.points) for k, c in recording.clouds.items()} == \
        {0: int((whose == 0).sum()), 1: int((whose == 1).sum())}
    assert recording.duration == pytest.approx(float(merged.fields["first_seen"].max()))
    replay = play(srv, recording)
    assert isinstance(replay, CloudReplay) and not replay.scene._bodies
    status = replay.scene._status.content
    assert status.startswith("**merged.pcd: cloud**  \n") and f"of {len(merged)}," in status
    half = recording.duration / 2
    replay.show(half)
    early = int((merged.fields["first_seen"] <= half).sum())
    assert 0 < sum(len(c.points) for c in replay.scene._clouds.values()) == early < len(merged)
    assert f"**points** {early} of {len(merged)}, first seen by {half:.1f} s" in \
        replay.scene._status.content
    # Points alone: one robot's, all of them, at any time.
    write_pcd(tmp_path / "bare.pcd", merged.points)
    bare = play(srv, load_run(tmp_path / "bare.pcd"))
    assert bare.rec.duration == 0.0 and len(bare.scene._clouds[0].points) == len(merged)
    for points, fields, needle in (
            (merged.points[:0], {}, "no points to show"),
            (merged.points[:5], {"robot": np.full(5, 0.5, np.float32)},
             "field robot: expected whole numbers from 0 to 255"),
            (merged.points[:5], {"first_seen": np.array([0, 1, np.nan, 2, 3], np.float32)},
             "field first_seen: NaN or infinite values")):
        write_pcd(tmp_path / "bad.pcd", points, fields=fields)
        with pytest.raises(RunError, match=needle):
            load_run(tmp_path / "bad.pcd")


def test_a_pcd_file_loads_in_the_browser_with_a_cloud_per_robot_and_no_body(run, server,
                                                                            browser):
    from viewer import load_run, play

    play(server[0], load_run(run / "merged.pcd"))
    browser.get(server[1])
    assert {"/robot_0", "/robot_1"} <= scene_nodes(browser, {"/robot_0", "/robot_1"})
    for k in (0, 1):
        expand(browser, f"/robot_{k}")
    clouds = {"/robot_0/cloud", "/robot_1/cloud"}
    nodes = scene_nodes(browser, clouds)
    assert clouds <= nodes and "/robot_0/body" not in nodes


def test_a_scans_surface_and_a_mesh_file_alone_are_shown_whole(scan_run, server, tmp_path):
    """scan.ply beside a scan's cloud is drawn as /surface under its own checkbox; a mesh file
    alone (what `mustaksheef mesh` writes) is a /surface of its own; a file that is no mesh is
    refused, naming it."""
    import trimesh

    from viewer import MeshRecording, MeshReplay, RunError, load_run, play

    srv, _ = server
    folder = tmp_path / "scan"
    shutil.copytree(scan_run, folder)
    box = trimesh.creation.box(extents=(4.0, 3.0, 1.2))
    box.export(folder / "scan.ply")
    replay = play(srv, load_run(folder))
    assert replay.rec.surface is not None and len(replay.rec.surface[1]) == len(box.faces)
    assert replay.scene._surface.visible
    mesh = play(srv, load_run(folder / "scan.ply"))
    assert isinstance(mesh.rec, MeshRecording) and isinstance(mesh, MeshReplay)
    assert mesh.scene._status.content == \
        "**scan.ply: mesh**  \n**faces** 12  \n**size** 4.00 x 3.00 x 1.20 m"
    (tmp_path / "bad.ply").write_text("ply\nnot a mesh\n")
    (tmp_path / "points.ply").write_bytes(trimesh.PointCloud(box.vertices).export(
        file_type="ply"))
    for name, message in (("bad.ply", f"cannot read {tmp_path / 'bad.ply'} as a mesh"),
                          ("points.ply", f"{tmp_path / 'points.ply'} holds no triangles"),
                          ("none.obj", f"cannot read {tmp_path / 'none.obj'}: No such file")):
        with pytest.raises(RunError) as error:
            load_run(tmp_path / name)
        assert str(error.value).startswith(message), error.value


def test_a_mesh_file_loads_in_the_browser_as_a_surface(server, browser, tmp_path):
    import trimesh

    from viewer import load_run, play

    trimesh.creation.box(extents=(4.0, 3.0, 1.2)).export(tmp_path / "room.glb")
    play(server[0], load_run(tmp_path / "room.glb"))
    browser.get(server[1])
    assert "/surface" in scene_nodes(browser, {"/surface"})


def test_the_viewer_binds_to_this_machine_and_says_where_it_is(server):
    from viewer import start_server

    srv, url = server
    assert url == f"http://127.0.0.1:{srv.get_port()}" and srv.get_host() == "127.0.0.1"
    taken = srv.get_port()
    other, other_url = start_server(port=taken)     # the port is taken: the next one
    try:
        assert other.get_port() != taken and other_url.endswith(f":{other.get_port()}")
    finally:
        other.stop()


@pytest.mark.parametrize("host, port, message", [
    ("127.0.0.1", 65536, "port must be a whole number from 0 to 65535, got 65536"),
    ("127.0.0.1", -1, "port must be"),
    ("192.0.2.1", 8080, "host '192.0.2.1': cannot listen there"),   # not this machine's
    ("no-such-host.invalid", 8080, "not an address or a name this machine knows"),
])
def test_a_host_or_port_it_cannot_serve_on_is_a_clear_error(host, port, message):
    # viser itself waits forever for a server that cannot start: run it where it can be
    # abandoned.
    import threading

    from viewer import ViewerError, start_server

    outcome = []

    def start():
        try:
            outcome.append(start_server(host=host, port=port)[0])
        except ViewerError as exc:
            outcome.append(exc)

    worker = threading.Thread(target=start, daemon=True)
    worker.start()
    worker.join(timeout=30)
    assert outcome, "start_server never returned"
    if not isinstance(outcome[0], ViewerError):
        outcome[0].stop()
    assert isinstance(outcome[0], ViewerError) and message in str(outcome[0])


def test_a_bad_run_folder_gets_a_clear_error(tmp_path, run):
    from viewer import RunError, load_run

    with pytest.raises(RunError, match="no replay.jsonl"):
        load_run(tmp_path)
    (tmp_path / "replay.jsonl").write_text('{"robots": 2}\nnot json\n')
    with pytest.raises(RunError, match="line 2 is not JSON"):
        load_run(tmp_path)
    # JSON, but not what a mission writes: each had got to the browser and a KeyError there.
    lines = (run / "replay.jsonl").read_text().splitlines()
    state = json.loads(lines[1])
    broken = [{**state, "t": "abc"}, {**state, "robots": state["robots"][:1]},
              {**state, "robots": [{**state["robots"][0], "estimate": None},
                                   *state["robots"][1:]]},
              {k: v for k, v in state.items() if k != "coverage"}]
    for bad, needle in zip(broken, ("t 'abc'", "a state without its 2 robots", "robot 0's state",
                                    "a state without a coverage"), strict=True):
        (tmp_path / "replay.jsonl").write_text(f"{lines[0]}\n{json.dumps(bad)}\n")
        with pytest.raises(RunError, match=f"line 2: {needle}"):
            load_run(tmp_path)
    assert len(load_run(run).entries) > 1      # the mission's own replay loads


def test_a_live_mission_feeds_the_viewer_as_it_runs(server):
    from viewer import LiveView

    srv, _ = server
    scene = box_room(6, 4, robots=[(1.0, 1.0, 0.0), (1.0, 2.5, 0.0)],
                     victims=[Victim(position=(4.5, 3.0), yaw=0.0)])
    live = LiveView(srv, 2)
    seen = []

    def watch(t, snapshot):
        live(t, snapshot)
        seen.append(t)

    import tempfile
    with tempfile.TemporaryDirectory() as out:
        result = run_mission(scene=scene, mission=MissionConfig(robots=2, fidelity="fast",
                                                                seed=1),
                             sim=SimConfig(), out=out, watch=watch)
    # Every step, and the end once more.
    assert len(seen) == round(result.summary["sim_time_s"] / MissionConfig().fast_dt) + 1
    assert live.updates >= 2 and live.map_updates >= 1
    assert set(live.scene._clouds) == {0, 1} and len(live.scene._clouds[0].points) > 100
    # The viewer shows the robots' own reports: the victim they found.
    assert len(live.scene._victim_nodes) == 1


def test_the_view_command_prints_where_the_viewer_is_and_refuses_a_bad_folder(run, scan_run,
                                                                             tmp_path):
    import subprocess
    import sys

    import trimesh

    trimesh.creation.box().export(tmp_path / "box.stl")
    # a mission's, a scan's, a cloud, a mesh
    for folder in (run, scan_run, run / "merged.pcd", tmp_path / "box.stl"):
        port = free_port()
        # As a context, the process's pipes are closed when it has ended.
        with subprocess.Popen([sys.executable, "-m", "digitize.cli", "view", str(folder),
                               "--port", str(port)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) as proc:
            try:
                line = proc.stdout.readline().strip()
                assert line == f"Viewer at http://127.0.0.1:{port}"
            finally:
                proc.terminate()
                proc.wait(timeout=30)
    missing = subprocess.run([sys.executable, "-m", "digitize.cli", "view", str(run),
                              "--scene", str(tmp_path / "none.yaml")],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and missing.stderr.strip().endswith(
        "none.yaml: cannot read: No such file or directory") and "Viewer at" not in missing.stdout
    bad = subprocess.run([sys.executable, "-m", "digitize.cli", "view", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().endswith(
        "no replay.jsonl or scan.pcd (is it the output folder of a mission or a scan, a PCD "
        "file or a mesh?)")
