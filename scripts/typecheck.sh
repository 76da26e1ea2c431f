#!/usr/bin/env bash
# mypy does not understand setuptools' package-dir mapping (shrinkfold.cad -> cad/ ...), so give
# it the installed shape: a tree of symlinks under build/typecheck, then `mypy -p shrinkfold`.
set -euo pipefail
cd "$(dirname "$0")/.."
tree=build/typecheck/shrinkfold
rm -rf build/typecheck && mkdir -p "$tree"
for f in shrinkfold/*; do ln -s "$PWD/$f" "$tree/"; done
for sub in cad sim masks; do ln -s "$PWD/$sub" "$tree/$sub"; done
MYPYPATH=build/typecheck exec .venv/bin/mypy --cache-dir build/.mypy_cache -p shrinkfold "$@"
