#!/bin/sh
# Makes the Python virtual environment of the ROS 2 test peer in $1: Cyclone DDS's Python binding,
# which bundles its C library (the middleware of ROS 2's rmw_cyclonedds_cpp). Idempotent.
set -eu
venv="$1"
if "$venv/bin/python" -c "import cyclonedds" 2>/dev/null; then
    exit 0
fi
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "cyclonedds==11.0.1"
"$venv/bin/python" -c "import cyclonedds"
