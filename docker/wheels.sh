#!/usr/bin/env bash
# The wheels docker/Dockerfile installs: pathsync and every one of its dependencies, built or
# downloaded on the host into docker/wheels/, for the image's Python (3.11 on this machine's
# architecture by default), so that the image build needs no network.
#
#   bash docker/wheels.sh                      # with python3 -m pip; PYTHON=.venv/bin/python to choose
#   PATHSYNC_WHEEL_PYTHON=3.12 bash docker/wheels.sh   # for a base image with Python 3.12
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-python3}
target=${PATHSYNC_WHEEL_PYTHON:-3.11}
arch=$(uname -m)
out=docker/wheels
rm -rf "$out"
mkdir -p "$out"
export PIP_DISABLE_PIP_VERSION_CHECK=1
"$py" -m pip wheel -q --no-deps -w "$out" .
# binary wheels only, for the target Python: any manylinux up to glibc 2.36 (Debian bookworm's)
platforms=(--platform "manylinux2014_$arch")
for minor in $(seq 17 36); do platforms+=(--platform "manylinux_2_${minor}_$arch"); done
"$py" -m pip download -q --only-binary=:all: --python-version "$target" --implementation cp \
    "${platforms[@]}" -d "$out" "$out"/pathsync-*.whl
echo "docker/wheels.sh: $(ls "$out" | wc -l) wheels for Python $target ($arch) in $out"
