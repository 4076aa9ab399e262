#!/usr/bin/env bash
# SUNDIALS CVODE for the co-simulation master's native loop (orchestrator/cosim/native/).
# Debian's libsundials-dev carries the headers and the static libraries; the master links
# libsundials_cvode.a statically (it contains the serial N_Vector, the dense matrix and
# linear solver and the Newton solver), so none of the package's long dependency list is
# needed: `apt-get download` + `dpkg -x` into build/sundials/ (no root needed when the apt
# lists are present; as root, `apt-get update` is run once if the download fails).
# Idempotent: does nothing when build/sundials/ is complete.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=build/sundials
HDR="$DEST/usr/include/cvode/cvode.h"
LIB="$DEST/usr/lib/x86_64-linux-gnu/libsundials_cvode.a"
if [[ -f "$HDR" && -f "$LIB" ]]; then
    exit 0
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
chmod 777 "$tmp"   # apt's _apt user writes the download when run as root
download() { (cd "$tmp" && apt-get download -qq libsundials-dev >/dev/null 2>&1); }
if ! download; then
    if [[ $(id -u) -eq 0 ]]; then
        apt-get update -qq
        download || { echo "setup: apt-get download libsundials-dev failed" >&2; exit 1; }
    else
        echo "setup: apt-get download libsundials-dev failed; run 'sudo apt-get update' first" >&2
        exit 1
    fi
fi
rm -rf "$DEST.partial"
mkdir -p "$DEST.partial"
dpkg -x "$tmp"/libsundials-dev_*.deb "$DEST.partial"
[[ -f "$DEST.partial/usr/include/cvode/cvode.h" ]] || { echo "setup: no cvode.h in libsundials-dev" >&2; exit 1; }
rm -rf "$DEST"
mv "$DEST.partial" "$DEST"
echo "setup: SUNDIALS $(grep -m1 'SUNDIALS_VERSION ' "$DEST/usr/include/sundials/sundials_config.h" | awk '{print $3}') unpacked into $DEST"
