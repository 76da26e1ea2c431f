#!/usr/bin/env bash
# Install the FreeCAD workbench (freecad/shrinkfold/) into FreeCAD's user Mod folder as a symlink
# to this repository, so FreeCAD imports freecad.shrinkfold and finds .venv/ beside it.
# FreeCAD 0.20.2 (Debian 12): the user Mod folder is ~/.local/share/FreeCAD/Mod (FACTS);
# tests point HOME at a temporary folder. Re-running replaces the link.
set -euo pipefail
cd "$(dirname "$0")/.."
mod="${SHRINKFOLD_FREECAD_MOD:-$HOME/.local/share/FreeCAD/Mod}"
mkdir -p "$mod"
was="$(readlink "$mod/shrinkfold" 2>/dev/null || true)"
rm -f "$mod/shrinkfold"
ln -s "$PWD" "$mod/shrinkfold"
if [ -n "$was" ] && [ "$was" != "$PWD" ]; then
  echo "install: FreeCAD workbench at $mod/shrinkfold now links to $PWD (it linked to $was)" >&2
else
  echo "install: FreeCAD workbench linked at $mod/shrinkfold -> $PWD" >&2
fi
