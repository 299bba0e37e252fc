#!/usr/bin/env bash
# What the Python packages need from the system, on Linux; installed when we can (root + apt),
# otherwise we say exactly what to run.
# - Open3D's wheels link against libusb-1.0, which a bare Debian/Ubuntu lacks; without it
#   `import open3d` fails.
# - PyBullet has wheels for CPython up to 3.11 only; on a newer Python (Debian 13's is 3.13)
#   pip builds it from source, which needs a C++ compiler and the interpreter's headers.
# PYTHON: the interpreter the venv is made with (the Makefile passes its own).
set -euo pipefail

if [ "$(uname -s)" != "Linux" ]; then
    exit 0
fi
python=${PYTHON:-python3}
missing=()
# ldconfig lives in /sbin, which a user's PATH may not hold (Debian's does not). Not
# `ldconfig -p | grep -q`: grep quits at the first match, and under pipefail the
# pipeline then fails whenever ldconfig is still writing (SIGPIPE), as if the library were
# missing.
libraries=$(PATH=$PATH:/sbin:/usr/sbin ldconfig -p 2>/dev/null || true)
if [[ $libraries != *libusb-1.0.so.0* ]]; then
    missing+=(libusb-1.0-0)
fi
# "3.13 1 1 /usr": its version, whether pip builds PyBullet for it (3.12 and newer), whether
# its headers are there, and where it is installed. No such interpreter: making the venv will
# say so.
version=none builds=0 headers=1 prefix=none
if command -v "$python" >/dev/null 2>&1; then
    if ! read -r version builds headers prefix < <("$python" -c 'import os, sys, sysconfig
print(f"{sys.version_info[0]}.{sys.version_info[1]}", int(sys.version_info >= (3, 12)),
      int(os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h"))),
      sys.base_prefix)'); then
        echo "system-deps: $python did not say its version (is it a Python 3?)" >&2
        exit 1
    fi
fi
if [ "$builds" = "1" ]; then
    if ! command -v c++ >/dev/null 2>&1 && ! command -v g++ >/dev/null 2>&1; then
        missing+=(g++)
    fi
    if [ "$headers" = "0" ]; then
        if [ "$prefix" != "/usr" ]; then
            echo "system-deps: PyBullet is built from source on Python $version and needs its" \
                "headers (Python.h), which $python ($prefix) lacks; install them" >&2
            exit 1
        fi
        missing+=("python$version-dev")
    fi
fi
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "system-deps: installing ${missing[*]} (for Open3D and PyBullet)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    exit 0
fi
echo "system-deps: the Python packages need ${missing[*]}. Run: sudo apt-get install -y" \
    "${missing[*]}" >&2
exit 1
