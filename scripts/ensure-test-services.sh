#!/usr/bin/env bash
# Installs what the test suite needs beyond Python packages (Debian): PostgreSQL for the store
# tests, Chromium for the dashboard's browser tests (Playwright drives the Debian build; its own
# browser download does not work offline). Does nothing when they are there; needs root.
set -euo pipefail
need=()
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || need+=(postgresql)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" != 0 ]; then
    echo "missing: ${need[*]}; install them (apt-get install ${need[*]}) or run this as root" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${need[@]}" >/dev/null
fi
