#!/usr/bin/env bash
# Size report of DUE firmware ELFs against the ATSAM3X8E's 512 KB flash and 96 KB SRAM.
# Flash holds .text (code, constants, vectors) and the initial values of .data; RAM holds
# .data, .bss and the stack section.  Exits non-zero if either is over.
set -euo pipefail
size_tool=$1; shift
flash_max=$((512 * 1024)); ram_max=$((96 * 1024))
status=0
for elf in "$@"; do
    read -r text data bss <<<"$("$size_tool" -A "$elf" | awk '
        $1 == ".text" || $1 == ".ARM.exidx" { t += $2 }
        $1 == ".data" { d += $2 }
        $1 == ".bss" || $1 == ".stack" { b += $2 }
        END { print t + 0, d + 0, b + 0 }')"
    flash=$((text + data)); ram=$((data + bss))
    awk -v n="$(basename "$elf")" -v f="$flash" -v fm="$flash_max" -v r="$ram" -v rm="$ram_max" \
        'BEGIN { printf "%s: flash %d / %d bytes (%.1f %%), RAM %d / %d bytes (%.1f %%, stack included)\n", n, f, fm, 100 * f / fm, r, rm, 100 * r / rm }'
    if ((flash > flash_max || ram > ram_max)); then
        echo "size: $(basename "$elf") does not fit" >&2
        status=1
    fi
done
exit $status
