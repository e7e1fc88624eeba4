#!/usr/bin/env bash
# Drake's VTK renderer draws depth images headless through EGL (libegl1,
# libgl1-mesa-dri); the replay test opens a replay in headless Chromium
# (chromium). Install them where we can (root with apt-get), otherwise name the
# exact command and stop.
set -euo pipefail
needed=(libegl1 libgl1-mesa-dri chromium)
missing=()
for pkg in "${needed[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing system packages for headless rendering and the replay test: ${missing[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
else
    echo "missing system packages for headless rendering and the replay test: ${missing[*]}" >&2
    echo "install them with: sudo apt-get install -y ${missing[*]}" >&2
    exit 1
fi
