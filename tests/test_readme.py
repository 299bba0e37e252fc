"""The README's Python examples, run as written: the library calls it shows must keep working.

Each ```python block runs in a folder of its own making, with the names a block leaves to the
reader (`grid`, `points`, ...) filled in and the files it reads written first; what its
comments promise is checked on what it leaves behind.
"""

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import trimesh

from digitize.pcd import write_pcd
from digitize.trajectory import planar_matrix
from sim.scene import load_scene, scene_mesh, truth_grid
from tests.helpers import HOUSE

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.M | re.S)


def _block(needle: str) -> str:
    found = [b for b in BLOCKS if needle in b]
    assert len(found) == 1, f"the README has {len(found)} Python blocks with {needle!r}"
    return found[0]


def _run(code: str, folder: Path, monkeypatch, **names) -> dict:
    (folder / "data").symlink_to(HOUSE.parents[1], target_is_directory=True)
    monkeypatch.chdir(folder)
    namespace = dict(names)
    exec(compile(code, str(README), "exec"), namespace)
    return namespace


def test_every_link_within_the_readme_names_one_of_its_headings():
    # GitHub's anchors: the heading in lower case, without punctuation, spaces as hyphens.
    text = re.sub(r"^```.*?^```", "", README.read_text(), flags=re.M | re.S)
    anchors = {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
               for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}
    links = re.findall(r"\]\(#([^)]+)\)", text)
    assert len(links) >= 10   # the contents
    assert [link for link in links if link not in anchors] == []
    files = re.findall(r"\]\(([^)#:]+)\)", text)
    assert [f for f in files if not (README.parent / f).exists()] == []


def test_every_python_block_is_one_of_those_checked_here():
    checked = ("run_mission", "generate_house", "import allocation", "merge_maps",
               "reconstruct_surface")
    assert len(BLOCKS) == len(checked)
    assert all(any(needle in b for b in BLOCKS) for needle in checked)


def test_the_mission_example(tmp_path, monkeypatch):
    ns = _run(_block("run_mission"), tmp_path, monkeypatch)
    summary = ns["result"].summary
    assert summary["ended_because"] == "all_victims_reached" and summary["max_duration_s"] > 0
    assert (tmp_path / "out" / "mission" / "summary.json").is_file()


def test_the_scene_and_pcd_example(tmp_path, monkeypatch):
    points = np.random.default_rng(0).random((100, 3)).astype(np.float32)
    ns = _run(_block("generate_house"), tmp_path, monkeypatch, points=points,
              i=np.arange(100, dtype=np.float32))
    assert set(np.unique(ns["grid"].data)) == {-1, 0, 100}
    assert ns["mapped"].walls == [] and len(ns["mapped"].blocks) > 100
    assert ns["rotunda"].walls == [] and len(ns["rotunda"].meshes[0].mesh().faces) > 1000
    round_house = load_scene(tmp_path / "round.yaml")
    assert len(round_house.victims) == 2 and round_house.meshes[0].file.endswith("rotunda.obj")
    lab = load_scene(tmp_path / "lab.yaml")
    assert len(lab.victims) == 3 and lab.blocks == ns["mapped"].blocks
    back = ns["read_pcd"]("cloud.pcd")
    assert np.array_equal(back.points, points) and len(back.fields["intensity"]) == 100


def test_the_allocation_example(tmp_path, monkeypatch):
    # The default house with its east half unknown: the frontiers lie where the map ends.
    grid = truth_grid(load_scene(HOUSE)).data.copy()
    grid[:, 130:] = -1
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    # A SLAM node's map message of the same grid: percent, -1 unknown.
    percent = np.where(grid == 0, 10, np.where(grid == 100, 80, -1)).astype(np.int8)
    msg = SimpleNamespace(data=percent.ravel().tolist(),
                          info=SimpleNamespace(height=grid.shape[0], width=grid.shape[1]))
    ns = _run(_block("import allocation"), tmp_path, monkeypatch, grid=grid,
              points=np.array([[0.5, 0.5], [2.0, 2.0]]), polygon=square, msg=msg)
    assert np.array_equal(ns["ros_grid"], grid)
    result = ns["result"]
    assert set(result.assignments) == {0, 1}
    assert all(f is not None and f.goal[0] > 5 for f in result.assignments.values())
    assert all(mask.shape == grid.shape for mask in result.areas.values())


def test_the_merge_example(tmp_path, monkeypatch):
    # Two scans of the house, west and east, overlapping in the middle, each in its own frame.
    mesh = scene_mesh(load_scene(HOUSE), include_floor=False)
    points, _ = trimesh.sample.sample_surface(mesh, 150_000, seed=1)
    T_west, T_east = planar_matrix(0.6, 4.7, 0.0), planar_matrix(9.0, 4.7, 2.0)
    for name, lo, hi, T in (("west", -1, 7.5, T_west), ("east", 4.0, 13, T_east)):
        part = points[(points[:, 0] >= lo) & (points[:, 0] < hi)]
        (tmp_path / name).mkdir()
        write_pcd(tmp_path / name / "scan.pcd",
                  ((part - T[:3, 3]) @ T[:3, :3]).astype(np.float32))
    ns = _run(_block("merge_maps"), tmp_path, monkeypatch)
    result = ns["result"]
    assert result.merged == [True, True] and result.refined == [False, True]
    error = np.linalg.inv(np.linalg.inv(T_west) @ T_east) @ result.transforms[1]
    assert np.hypot(*error[:2, 3]) < 0.05
    assert (tmp_path / "merged.pcd").is_file() and (tmp_path / "merged.yaml").is_file()



def test_the_surface_example(tmp_path, monkeypatch):
    """Two rooms scanned from a track that drives from the west room into the east one."""
    from digitize.trajectory import Trajectory, poses_from_planar, write_tum
    from tests.digitize.test_surface import distance_to, two_rooms

    points, _, truth = two_rooms()
    (tmp_path / "scan").mkdir()
    east = points[:, 0] > 2.0
    write_pcd(tmp_path / "scan" / "scan.pcd", points.astype(np.float32),
              fields={"first_seen": east.astype(np.float32)})
    write_tum(tmp_path / "scan" / "trajectory_est.tum", Trajectory(
        np.array([10.0, 11.0]), poses_from_planar(np.array([1.0, 3.0]), np.ones(2), np.zeros(2))))
    ns = _run(_block("reconstruct_surface"), tmp_path, monkeypatch)
    surface = ns["surface"]
    assert np.allclose(ns["seen_from"][east], [3.0, 1.0, 0.25])
    assert len(surface.faces) <= 100_000
    house = trimesh.load(tmp_path / "house.ply", force="mesh")
    assert len(house.faces) == len(surface.faces)
    on_mesh, _ = trimesh.sample.sample_surface(house, 5000, seed=0)
    assert distance_to(truth, on_mesh).mean() < 0.01
