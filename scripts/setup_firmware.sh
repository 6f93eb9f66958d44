#!/usr/bin/env bash
# The AVR toolchain and simavr for firmware/ (Debian/Ubuntu packages): installed when missing and we are
# root (these machines, CI), otherwise the exact command is printed and the setup fails.
set -euo pipefail
pkgs=(gcc-avr avr-libc binutils-avr simavr libsimavr-dev)
missing=()
command -v avr-gcc >/dev/null 2>&1 || missing+=(gcc-avr binutils-avr)
[ -f /usr/lib/avr/include/avr/io.h ] || missing+=(avr-libc)
[ -f /usr/include/simavr/sim_avr.h ] || missing+=(simavr libsimavr-dev)
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "setup_firmware: installing ${pkgs[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${pkgs[@]}" >/dev/null
  command -v avr-gcc >/dev/null
else
  echo "setup_firmware: the AVR toolchain is missing; install it with:" >&2
  echo "  sudo apt-get install -y ${pkgs[*]}" >&2
  exit 1
fi
