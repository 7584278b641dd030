#!/bin/sh
# Builds this folder's CGAL tools and prints the path of each binary, one a line.
#   sh bench/cgal_ref/build.sh [cgal_sdf_seg] [cgal_partition_dump]   (default: cgal_sdf_seg)
# Into $CGAL_REF_BUILD, default build/cgal_ref at the repository root (gitignored). A tool is
# compiled again only when its source, the flags, g++ or CGAL's version changed (the hash of
# those is kept beside the binary); a lock keeps parallel test workers from compiling twice.
# Needs Debian's CGAL (header-only): apt-get install -y g++ libcgal-dev libgmp-dev libmpfr-dev
set -eu
here=$(cd "$(dirname "$0")" && pwd)
out=${CGAL_REF_BUILD:-$here/../../build/cgal_ref}
mkdir -p "$out"
out=$(cd "$out" && pwd)
flags="-O3 -DNDEBUG -std=c++17"
libs="-lgmp -lmpfr"
[ $# -gt 0 ] || set -- cgal_sdf_seg

exec 9>"$out/.lock"
if command -v flock >/dev/null 2>&1; then flock 9; fi
for name; do
  src=$here/$name.cpp
  [ -f "$src" ] || { echo "build.sh: no tool '$name' (no $src)" >&2; exit 2; }
  exe=$out/$name
  hash=$({
    cat "$src"
    echo "$flags $libs"
    g++ -dumpfullversion
    printf '#include <CGAL/version.h>\nCGAL_VERSION_NR\n' | g++ -E -P -x c++ - 2>/dev/null || true
  } | sha256sum | cut -d' ' -f1)
  if [ ! -x "$exe" ] || [ "$(cat "$exe.sha256" 2>/dev/null)" != "$hash" ]; then
    echo "build.sh: compiling $name (about 30 s of CPU)" >&2
    # shellcheck disable=SC2086  # flags and libs are word lists
    g++ $flags "$src" -o "$exe.tmp" $libs
    mv "$exe.tmp" "$exe"
    echo "$hash" >"$exe.sha256"
  fi
  echo "$exe"
done
