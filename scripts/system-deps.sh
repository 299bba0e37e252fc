#!/usr/bin/env bash
# Open3D's wheels link against libusb-1.0, which a bare Debian/Ubuntu lacks; without it
# `import open3d` fails. Install it when we can (root + apt), otherwise say exactly what to run.
set -euo pipefail

if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    exit 0
fi
if [ "$(uname -s)" != "Linux" ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "system-deps: installing libusb-1.0-0 (needed by Open3D)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    exit 0
fi
echo "system-deps: Open3D needs libusb-1.0. Run: sudo apt-get install -y libusb-1.0-0" >&2
exit 1
