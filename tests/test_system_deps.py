"""scripts/system-deps.sh, which `make venv` runs first: what it asks the system for, and when.

Each run has a PATH of its own, without apt-get, so the script says what to install instead of
installing it; the interpreter is a stand-in that answers the script's question.
"""

import ctypes.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "system-deps.sh"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the script checks Linux systems only")
needs_libusb = pytest.mark.skipif(ctypes.util.find_library("usb-1.0") is None,
                                  reason="libusb-1.0 is not installed here")


def run(tmp_path, *, version="3.13", headers=True, prefix="/usr", compiler=False,
        broken=False):
    """The script with a PATH of bash, uname, id, cat and grep only (and a stand-in g++ with
    `compiler`), and PYTHON a stand-in for a Python `version` (with its headers or not,
    installed under `prefix`; `broken`, one that fails whatever it is asked)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for tool in ("bash", "uname", "id", "cat", "grep"):
        found = shutil.which(tool, path=os.environ["PATH"] + ":/sbin:/usr/sbin")
        if found and not (bin_dir / tool).exists():
            (bin_dir / tool).symlink_to(found)
    if compiler:
        (bin_dir / "g++").write_text("#!/bin/sh\n")
        (bin_dir / "g++").chmod(0o755)
    builds = int(tuple(int(v) for v in version.split(".")) >= (3, 12))
    python = tmp_path / "python"
    python.write_text(f'#!/bin/sh\necho "{version} {builds} {int(headers)} {prefix}"\n'
                      if not broken else "#!/bin/sh\nexit 3\n")
    python.chmod(0o755)
    return subprocess.run([shutil.which("bash"), str(SCRIPT)], capture_output=True, text=True,
                          env={"PATH": str(bin_dir), "PYTHON": str(python)})


@needs_libusb
def test_a_python_that_pybullet_has_wheels_for_needs_nothing_more(tmp_path):
    # No compiler on the PATH, no headers: 3.11 gets PyBullet's wheel.
    result = run(tmp_path, version="3.11", headers=False)
    assert (result.returncode, result.stderr) == (0, "")


@needs_libusb
def test_a_newer_python_is_told_to_install_a_compiler_and_its_headers(tmp_path):
    result = run(tmp_path, version="3.13", headers=False)
    assert result.returncode == 1
    assert result.stderr.strip().endswith("Run: sudo apt-get install -y g++ python3.13-dev")


@needs_libusb
def test_a_newer_python_with_a_compiler_and_headers_needs_nothing_more(tmp_path):
    result = run(tmp_path, version="3.12", compiler=True)
    assert (result.returncode, result.stderr) == (0, "")


def test_headers_that_apt_cannot_give_are_named_with_the_interpreter(tmp_path):
    result = run(tmp_path, version="3.13", headers=False, prefix="/opt/python3.13")
    assert result.returncode == 1
    assert "Python.h" in result.stderr and "/opt/python3.13" in result.stderr


@needs_libusb
def test_libusb_is_found_without_sbin_on_the_path_every_time(tmp_path):
    # A user's PATH on Debian has no /sbin, where ldconfig is; and `ldconfig -p | grep -q`
    # under pipefail failed one run in four here (grep's early exit, SIGPIPE), as if libusb
    # were missing.
    for _ in range(20):
        result = run(tmp_path, version="3.11")
        assert (result.returncode, result.stderr) == (0, "")


def test_an_interpreter_that_does_not_answer_is_named(tmp_path):
    result = run(tmp_path, broken=True)
    assert result.returncode == 1
    assert result.stderr.strip() == (f"system-deps: {tmp_path / 'python'} did not say its "
                                     "version (is it a Python 3?)")
