#!/usr/bin/env bash
# Install everything shrinkfold needs on Debian 12: system packages (as root or through sudo),
# then .venv/ with the pinned Python dependencies and shrinkfold itself (editable).
# Re-running skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(python3 python3-venv python3-dev build-essential pkg-config
  freecad openscad xvfb xauth libsuitesparse-dev fonts-dejavu-core chromium imagemagick)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "install: apt packages: ${missing[*]}" >&2
  if [ "$(id -u)" -eq 0 ]; then SUDO=(); else SUDO=(sudo); fi
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "install: shrinkfold needs Python 3.11 ($PYTHON is $("$PYTHON" --version 2>&1))" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "install: creating .venv with $("$PYTHON" --version)" >&2
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade "pip>=24" "setuptools>=68" wheel
echo "install: pinned Python packages (requirements.lock)" >&2
.venv/bin/python -m pip install -q -r requirements.lock
# build123d's cadquery-ocp-novtk and cadquery's cadquery-ocp unpack into the same OCP/ folder;
# whichever came last wins. cadquery needs the VTK build (FACTS), which build123d also accepts.
if ! .venv/bin/python -c 'import cadquery, build123d' 2>/dev/null; then
  echo "install: restoring the VTK build of OCP (folder clash)" >&2
  .venv/bin/python -m pip install -q --force-reinstall --no-deps cadquery-ocp==7.9.3.1.1
fi
.venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
.venv/bin/python -c 'import cadquery, build123d, manifold3d, shrinkfold.cli' \
  || { echo "install: the CAD stack does not import" >&2; exit 1; }
# numba compiles the solver's kernels once into sim/__pycache__; do it here, not in the first build
echo "install: compiling the solver's kernels (numba)" >&2
.venv/bin/python -c 'from shrinkfold.sim.kernels import main; main()' >&2
touch .venv/.shrinkfold-installed
echo "install: done (.venv/bin/shrinkfold)" >&2
