#!/usr/bin/env bash
# Install the Debian packages the tests need (.ci/apt-packages.txt), when we may.
# As root with apt-get: installs what is missing. Otherwise: says what is missing and
# carries on; the tests that need those tools skip with a reason naming the package.
set -euo pipefail
list="$(dirname "$0")/../.ci/apt-packages.txt"
mapfile -t wanted < <(grep -v -E '^\s*(#|$)' "$list" || true)
[ ${#wanted[@]} -eq 0 ] && exit 0
missing=()
for pkg in "${wanted[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null || echo "warning: apt-get update failed; trying the install anyway"
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
    || echo "warning: could not install ${missing[*]}; the tests that need them will skip"
else
  echo "note: not root (or no apt-get); missing Debian packages: ${missing[*]}"
  echo "      the tests that need them will skip; install them with: sudo apt-get install ${missing[*]}"
fi
