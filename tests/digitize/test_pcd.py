import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from digitize.pcd import PcdError, read_pcd, write_pcd

MODES = ["ascii", "binary", "binary_compressed"]


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    fields = {"intensity": rng.uniform(0, 1, n).astype(np.float32),
              "robot": rng.integers(0, 3, n).astype(np.uint16),
              "beam": rng.integers(0, 16, n).astype(np.uint16)}
    return points, fields


@pytest.mark.parametrize("mode", MODES)
def test_round_trip_keeps_every_field_exactly(tmp_path, mode):
    points, fields = _cloud()
    write_pcd(tmp_path / "c.pcd", points, fields=fields, data=mode)
    cloud = read_pcd(tmp_path / "c.pcd")
    assert cloud.points.dtype == np.float32
    assert np.array_equal(cloud.points, points)
    for name, values in fields.items():
        assert cloud.fields[name].dtype == values.dtype
        assert np.array_equal(cloud.fields[name], values)


@pytest.mark.parametrize("mode", MODES)
def test_open3d_reads_ours_and_we_read_open3ds(tmp_path, mode):
    o3d = pytest.importorskip("open3d")
    points, fields = _cloud()
    write_pcd(tmp_path / "ours.pcd", points, fields=fields, data=mode)
    theirs = o3d.t.io.read_point_cloud(str(tmp_path / "ours.pcd"))
    assert np.array_equal(theirs.point.positions.numpy(), points)
    assert np.array_equal(theirs.point["intensity"].numpy().ravel(), fields["intensity"])
    # And back: Open3D writes (its own writer, float32 positions) and we read.
    out = tmp_path / "o3d.pcd"
    o3d.t.io.write_point_cloud(str(out), theirs, write_ascii=(mode == "ascii"),
                               compressed=(mode == "binary_compressed"))
    again = read_pcd(out)
    assert np.allclose(again.points, points, atol=1e-5)
    assert np.allclose(again.fields["intensity"], fields["intensity"], atol=1e-6)


@pytest.mark.skipif(shutil.which("pcl_convert_pcd_ascii_binary") is None,
                    reason="PCL's tools are not installed (apt-get install pcl-tools)")
@pytest.mark.parametrize("mode", MODES)
def test_pcl_reads_ours(tmp_path, mode):
    points, fields = _cloud()
    write_pcd(tmp_path / "ours.pcd", points, fields=fields, data=mode)
    subprocess.run(["pcl_convert_pcd_ascii_binary", str(tmp_path / "ours.pcd"),
                    str(tmp_path / "pcl.pcd"), "0"], check=True, capture_output=True)
    seen_by_pcl = read_pcd(tmp_path / "pcl.pcd")
    assert np.allclose(seen_by_pcl.points, points, atol=1e-5)
    assert np.array_equal(seen_by_pcl.fields["robot"], fields["robot"])


@settings(max_examples=40, deadline=None)
@given(points=hnp.arrays(np.float32, st.tuples(st.integers(1, 60), st.just(3)),
                         elements=st.floats(-1e4, 1e4, width=32)),
       mode=st.sampled_from(MODES))
def test_any_finite_cloud_round_trips(tmp_path_factory, points, mode):
    path = tmp_path_factory.mktemp("p") / "c.pcd"
    write_pcd(path, points, fields={"value": points[:, 0] * 2}, data=mode)
    cloud = read_pcd(path)
    assert np.array_equal(cloud.points, points)
    assert np.array_equal(cloud.fields["value"], points[:, 0] * 2)


def test_empty_cloud_round_trips(tmp_path):
    for mode in MODES:
        write_pcd(tmp_path / f"{mode}.pcd", np.zeros((0, 3)), data=mode)
        assert len(read_pcd(tmp_path / f"{mode}.pcd")) == 0


def test_positions_are_written_as_float32_even_from_float64(tmp_path):
    write_pcd(tmp_path / "c.pcd", np.ones((3, 3), dtype=np.float64))
    header = (tmp_path / "c.pcd").read_bytes().split(b"DATA")[0].decode()
    assert "SIZE 4 4 4" in header and "TYPE F F F" in header


def _good(tmp_path, mode):
    points, fields = _cloud(50)
    path = tmp_path / f"{mode}.pcd"
    write_pcd(path, points, fields=fields, data=mode)
    return path, path.read_bytes()


@pytest.mark.parametrize("mode", MODES)
def test_truncated_data_is_an_error(tmp_path, mode):
    path, blob = _good(tmp_path, mode)
    path.write_bytes(blob[:-40])
    with pytest.raises(PcdError, match="truncated|does not decompress"):
        read_pcd(path)


@pytest.mark.parametrize("edit, message", [
    (lambda h: h.replace(b"SIZE 4 4 4 4 2 2", b"SIZE 4 4 4 4 2"), "SIZE has 5 entries"),
    (lambda h: h.replace(b"POINTS 50", b"POINTS 49"), "POINTS 49 is not WIDTH"),
    (lambda h: h.replace(b"TYPE F F F F U U", b"TYPE F F F F U Q"), "TYPE Q"),
    (lambda h: h.replace(b"DATA binary", b"DATA zip"), "unknown DATA mode"),
    (lambda h: h.replace(b"FIELDS x y z", b"FIELDS a y z"), "no 'x'"),
    (lambda h: h.replace(b"WIDTH 50", b"WIDTH fifty"), "must be numbers"),
    (lambda h: h.replace(b"VERSION 0.7\n", b""), None),  # VERSION is optional: still readable
    (lambda h: h.replace(b"HEIGHT 1\n", b""), "no HEIGHT"),
    (lambda h: h.replace(b"VERSION", b"VERSON"), "unknown header line"),
])
def test_broken_headers_are_errors_that_say_what(tmp_path, edit, message):
    path, blob = _good(tmp_path, "binary")
    path.write_bytes(edit(blob))
    if message is None:
        assert len(read_pcd(path)) == 50
        return
    with pytest.raises(PcdError, match=message):
        read_pcd(path)


def test_ascii_rows_with_wrong_counts_are_errors(tmp_path):
    path, blob = _good(tmp_path, "ascii")
    lines = blob.split(b"\n")
    lines[15] = lines[15] + b" 7"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(PcdError, match="point 4 has 7 values"):
        read_pcd(path)


def test_not_a_pcd_and_missing_file(tmp_path):
    junk = tmp_path / "junk.pcd"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(PcdError):
        read_pcd(junk)
    with pytest.raises(PcdError, match="cannot read"):
        read_pcd(tmp_path / "nope.pcd")


def test_a_failed_write_leaves_no_file_and_keeps_the_old_one(tmp_path):
    path = tmp_path / "c.pcd"
    points, _ = _cloud(10)
    write_pcd(path, points)
    before = path.read_bytes()
    with pytest.raises(PcdError):
        write_pcd(path, points, fields={"bad": np.ones(3)})  # wrong length
    with pytest.raises(PcdError):
        write_pcd(tmp_path / "other.pcd", np.ones((4, 2)))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pcd"]


def test_a_folder_where_the_file_would_go_is_an_output_error(tmp_path):
    from digitize.errors import OutputError

    (tmp_path / "taken.pcd").mkdir()
    with pytest.raises(OutputError, match="taken.pcd: cannot write"):   # IsADirectoryError
        write_pcd(tmp_path / "taken.pcd", _cloud(10)[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.pcd"]   # no temporary left
