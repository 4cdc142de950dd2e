#!/usr/bin/env bash
# Installs what the test suite needs beyond Python packages (Debian): PostgreSQL for the store
# tests, Chromium for the dashboard's browser tests (Playwright drives the Debian build; its own
# browser download does not work offline), a LaTeX and poppler's tools for the export tests
# (tables compile with pdflatex, figures embed no Type 3 font). Does nothing when they are
# there; needs root.
set -euo pipefail
need=()
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || need+=(postgresql)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
lean=()  # without their recommended packages (TeX's are hundreds of MB of fonts and docs)
command -v pdflatex >/dev/null 2>&1 || lean+=(texlive-latex-base texlive-latex-recommended)
command -v pdffonts >/dev/null 2>&1 || lean+=(poppler-utils)
if [ $(( ${#need[@]} + ${#lean[@]} )) -gt 0 ]; then
  if [ "$(id -u)" != 0 ]; then
    echo "missing: ${need[*]} ${lean[*]}; install them (apt-get install ...) or run this as root" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  [ ${#need[@]} -eq 0 ] || apt-get install -y -qq "${need[@]}" >/dev/null
  [ ${#lean[@]} -eq 0 ] || apt-get install -y -qq --no-install-recommends "${lean[@]}" >/dev/null
fi
