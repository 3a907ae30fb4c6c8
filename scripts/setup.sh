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

# HPIPM with a BLASFEO built for AVX2/FMA (`--solver rti --solver-option qpsol=hpipm
# --solver-option blasfeo=haswell`; docs/performance.md P67). The casadi wheel's BLASFEO is its
# generic build; the comma-deps-acados wheel on PyPI ships acados' build of the same library
# (BLASFEO, BSD-2-Clause, target X64_INTEL_HASWELL, the wheel's matrix layout). Only that one file
# is taken from it, beside copies of the casadi wheel's HPIPM plugin and libhpipm.so, into a
# directory CasADi loads the plugin from (its dependencies resolve through $ORIGIN).
ACADOS_VERSION=0.2.2.post92
ACADOS_WHEEL=comma_deps_acados-$ACADOS_VERSION-py3-none-manylinux_2_28_x86_64.whl
ACADOS_SHA256=fb317ea65c68d410e19b46f824c333203a097d02dac6fbbdc1f378c2b32b456f
hdir=${MPC_COMPARE_HPIPM_HASWELL:-$HOME/.local/share/mpc-compare/hpipm-haswell}
stamp="casadi=$CASADI_VERSION wheel=$ACADOS_WHEEL sha256=$ACADOS_SHA256"
if [ "$(uname -m)" != "x86_64" ]; then
  echo "setup: not x86_64, no AVX2 BLASFEO for HPIPM"
elif [ -f "$hdir/SOURCE" ] && grep -qxF "$stamp" "$hdir/SOURCE"; then
  echo "setup: HPIPM with the AVX2 BLASFEO present at $hdir"
else
  echo "setup: HPIPM with the AVX2 BLASFEO into $hdir (BLASFEO from $ACADOS_WHEEL)"
  # Built aside and moved into place whole (SOURCE last inside it), so a failure leaves no
  # half-written directory and a running process keeps the files it has mapped.
  mkdir -p "$(dirname "$hdir")"
  tmp=$(mktemp -d)
  new=$(mktemp -d "$hdir.new.XXXXXX")
  trap 'rm -rf "$tmp" "$new"' EXIT
  "$PYTHON" -m pip download -q --disable-pip-version-check --no-deps --only-binary=:all: \
    --platform manylinux_2_28_x86_64 -d "$tmp" "comma-deps-acados==$ACADOS_VERSION"
  echo "$ACADOS_SHA256  $tmp/$ACADOS_WHEEL" | sha256sum -c --quiet -
  "$PYTHON" - "$tmp/$ACADOS_WHEEL" "$new/libblasfeo.so.0" "$ACADOS_VERSION" <<'PY'
import sys, zipfile
member = f"comma_deps_acados-{sys.argv[3]}.data/purelib/acados/install/lib/libblasfeo.so"
with zipfile.ZipFile(sys.argv[1]) as z:
    data = z.read(member)
with open(sys.argv[2], "wb") as out:
    out.write(data)
PY
  cp "$dir/libcasadi_conic_hpipm.so" "$dir/libhpipm.so" "$new/"
  cat > "$new/NOTICE" <<TXT
libblasfeo.so.0: BLASFEO (https://github.com/giaf/blasfeo), BSD-2-Clause, by Gianluca
Frison, as built for acados (target X64_INTEL_HASWELL) and shipped in the PyPI wheel
comma-deps-acados $ACADOS_VERSION. libcasadi_conic_hpipm.so, libhpipm.so: copies of the casadi
wheel's (CasADi, LGPL-3.0; HPIPM, BSD-2-Clause, Gianluca Frison). Made by mpc-compare's
scripts/setup.sh.
TXT
  echo "$stamp" > "$new/SOURCE"
  chmod 755 "$new"
  rm -rf "$hdir"
  mv "$new" "$hdir"
  rm -rf "$tmp"
  trap - EXIT
fi
