"""What `pip install` puts in place: the wheel built from this checkout."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from digitize.cli import DEFAULT_SCENE

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory) -> set[str]:
    # Built from a copy: setuptools builds in the source tree, and a build/ left from an
    # earlier build would go into the wheel (and this one would be left in the checkout).
    source = tmp_path_factory.mktemp("source") / "mustaksheef"
    out = tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "out", "build", "*.egg-info", "__pycache__", ".pytest_cache"))
    # Offline, with the setuptools installed beside the suite (the dev extra).
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-index",
                    "--no-build-isolation", "-w", str(out), str(source)], check=True)
    (wheel,) = out.glob("mustaksheef-*.whl")
    with zipfile.ZipFile(wheel) as z:
        return set(z.namelist())


def test_the_wheel_holds_every_scene_map_and_route(wheel_names):
    data = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "data").rglob("*")
                  if p.is_file())
    assert data, "no files under data/"
    assert [name for name in data if name not in wheel_names] == []


def test_the_default_house_lies_where_the_installed_cli_looks(wheel_names):
    # DEFAULT_SCENE is found from digitize/cli.py's own place: the same in the wheel.
    cli = Path(sys.modules["digitize.cli"].__file__).resolve()
    where = DEFAULT_SCENE.relative_to(cli.parent.parent).as_posix()
    assert "digitize/cli.py" in wheel_names
    assert where in wheel_names
