#!/usr/bin/env bash
# Install what mpc-compare needs to build and test, idempotently:
#   - Debian packages: libclang-dev (bindgen), g++ and pkg-config (the C++ shim),
#     coinor-libipopt-dev (Debian's Ipopt 3.11.9, the independent second backend for cross-checks),
#     librsvg2-bin (rsvg-convert: PNG copies of the SVG figures)
#   - the pinned CasADi wheel from PyPI (libcasadi, headers, the IPOPT 3.14 plugin) plus numpy for
#     the Python cross-check scripts.
# Safe to re-run: each step checks first and only installs what is missing.
set -euo pipefail

CASADI_VERSION=3.8.2
PYTHON=${PYTHON:-python3}

need_apt=()
for pkg in libclang-dev g++ pkg-config coinor-libipopt-dev librsvg2-bin; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
else
  echo "setup: Debian packages present"
fi

have=$("$PYTHON" -c "import importlib.metadata as m; print(m.version('casadi'))" 2>/dev/null || true)
if [ "$have" != "$CASADI_VERSION" ]; then
  echo "setup: installing casadi==$CASADI_VERSION (found: ${have:-none})"
  "$PYTHON" -m pip install -q --disable-pip-version-check "casadi==$CASADI_VERSION"
else
  echo "setup: casadi $CASADI_VERSION present"
fi
"$PYTHON" -c "import numpy" 2>/dev/null || "$PYTHON" -m pip install -q --disable-pip-version-check numpy
# The identification cross-check's independent reference (scripts/crosscheck_ident.py).
"$PYTHON" -c "import nfoursid, pandas, matplotlib" 2>/dev/null ||
  "$PYTHON" -m pip install -q --disable-pip-version-check nfoursid==1.0.2 pandas==3.1.2 matplotlib==3.11.2

dir=$("$PYTHON" -c "import importlib.util as u, os; print(os.path.dirname(u.find_spec('casadi').origin))")
echo "setup: CasADi at $dir"
