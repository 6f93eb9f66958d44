#!/usr/bin/env bash
# size_check.sh AVR_SIZE ELF RAM_BYTES FLASH_BYTES RAM_MAX_PCT FLASH_MAX_PCT
# Prints RAM (.data + .bss) and flash (.text + .data) use of an AVR ELF; fails above the limits.
set -euo pipefail
read -r text data bss _ < <("$1" -A "$2" | awk '$1==".text"{t=$2} $1==".data"{d=$2} $1==".bss"{b=$2} END{print t+0, d+0, b+0}')
ram=$((data + bss)); flash=$((text + data))
ram_pct=$((ram * 1000 / $3)); flash_pct=$((flash * 1000 / $4))
name=$(basename "$2" .elf)
printf 'SIZE %s: RAM %d / %d bytes (%d.%d %%, limit %d %%), flash %d / %d bytes (%d.%d %%, limit %d %%)\n' \
  "$name" "$ram" "$3" $((ram_pct / 10)) $((ram_pct % 10)) "$5" "$flash" "$4" $((flash_pct / 10)) $((flash_pct % 10)) "$6"
if [ $((ram * 100)) -gt $(($3 * $5)) ] || [ $((flash * 100)) -gt $(($4 * $6)) ]; then
  echo "SIZE $name: over the limit" >&2
  exit 1
fi
