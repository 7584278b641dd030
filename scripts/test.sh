#!/usr/bin/env bash
# Installs everything the test suite needs on a fresh Debian 12 machine and runs it.
# System packages: CGAL and a C++ compiler for the CGAL reference (tests compare the
# project's SDF segmentation with CGAL's own). Python packages: the project with [test].
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
for pkg in g++ libcgal-dev libgmp-dev libmpfr-dev chromium; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing Debian packages: ${need[*]}"
  sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}" >/dev/null
fi

python3 -m pip install -q --disable-pip-version-check -e '.[test,ray]'
python3 -m ruff check planner server annotator db tests bench
# the CGAL reference (compiled again only when its sources change); the CGAL tests need it
sh bench/cgal_ref/build.sh cgal_sdf_seg cgal_partition_dump >/dev/null
exec python3 -m pytest -n 2 -q "$@"
