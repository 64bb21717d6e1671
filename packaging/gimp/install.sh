#!/bin/sh
# Install the Stained Glass (Voronoi) plug-in into GIMP 3's plug-ins folder (Linux, BSD).
#
#   ./install.sh                 # into your GIMP 3 profile (or $GIMP3_DIRECTORY)
#   ./install.sh --flatpak       # into the profile of GIMP's Flatpak (org.gimp.GIMP)
#   ./install.sh DIR             # into the plug-ins folder DIR
#
# Run it from the built bundle (build/gimp, or the unpacked zip).  From a clone of the
# repository (packaging/gimp/install.sh) it builds the bundle first.  Restart GIMP after.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
name=vitrail-stained-glass

if [ ! -d "$here/$name" ] && [ -f "$here/build.py" ]; then
    repo=$(cd "$here/../.." && pwd)
    python3 "$here/build.py" --out "$repo/build/gimp" >/dev/null
    exec "$repo/build/gimp/install.sh" "$@"
fi
if [ ! -f "$here/$name/$name.py" ]; then
    echo "install.sh: $here/$name is missing; run install.sh from the plug-in bundle" >&2
    exit 1
fi

flatpak=no
case "${1:-}" in
    --flatpak) flatpak=yes; target=$HOME/.var/app/org.gimp.GIMP/config/GIMP/3.0/plug-ins ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    "") target=${GIMP3_DIRECTORY:-${XDG_CONFIG_HOME:-$HOME/.config}/GIMP/3.0}/plug-ins ;;
    *) target=$1 ;;
esac

mkdir -p "$target"
# Replace an older copy as a whole, so no stale engine module survives an upgrade.
rm -rf "$target/$name.new"
cp -R "$here/$name" "$target/$name.new"
rm -rf "$target/$name"
mv "$target/$name.new" "$target/$name"
chmod 755 "$target/$name/$name.py"
echo "Installed into $target/$name"
echo "Restart GIMP; the filter is Filters > Artistic > Stained Glass (Voronoi)."

# The plug-in runs with the python3 GIMP finds on PATH (pygimp.interp); check it has the
# engine's two dependencies, and say how to get them if not.
if [ "$flatpak" = yes ]; then
    check="flatpak run --command=python3 org.gimp.GIMP"
else
    check=python3
fi
if ! $check -c 'import numpy, scipy' 2>/dev/null; then
    echo
    echo "GIMP's Python ($check) lacks numpy or scipy, which the filter needs. Install them:"
    if [ "$flatpak" = yes ]; then
        echo "  flatpak run --command=python3 org.gimp.GIMP -m pip install --user numpy scipy"
    else
        echo "  Debian/Ubuntu: sudo apt install python3-numpy python3-scipy"
        echo "  Fedora:        sudo dnf install python3-numpy python3-scipy"
        echo "  Arch:          sudo pacman -S python-numpy python-scipy"
    fi
elif ! $check -c 'import sys, numba; sys.exit(tuple(map(int, numba.__version__.split(".")[:2])) < (0, 59))' 2>/dev/null; then
    echo
    echo "Optional: numba 0.59 or newer in GIMP's Python ($check) makes the filter about"
    echo "5 times faster (pip install --user numba, or your distribution's python3-numba)."
fi
