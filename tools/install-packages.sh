#!/usr/bin/env bash
# Installs the Debian packages named on the command line that are missing
# (apt-get, as root or with sudo); a name with an :ARCH suffix first adds
# that foreign architecture. Used by tools/setup.sh, .ci/run and
# tools/test-aarch64.sh.
#
#   tools/install-packages.sh PACKAGE...
set -euo pipefail
missing=()
for p in "$@"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -gt 0 ] || exit 0
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
echo "install-packages: installing ${missing[*]}"
for p in "${missing[@]}"; do
  case "$p" in
    *:*) dpkg --print-foreign-architectures | grep -qx "${p#*:}" || $sudo dpkg --add-architecture "${p#*:}" ;;
  esac
done
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
