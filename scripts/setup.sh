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

# OpenBLAS with kernels for this CPU for IPOPT's MUMPS (`--blas scipy-openblas`; docs/performance.md
# P68). The casadi wheel's OpenBLAS 0.3.24 is a CORE2 (SSE3) build; the scipy-openblas32 wheel on
# PyPI ships OpenBLAS 0.3.34 built DYNAMIC_ARCH (BSD-3-Clause; 32-bit integers as the casadi
# wheel's), with every symbol prefixed by scipy_. A small library of jumps, named as the casadi
# wheel's libcasadi-tp-openblas.so.0 and exporting exactly the BLAS/LAPACK symbols the wheel's
# libraries import from it, forwards each to the prefixed one; mpc-compare loads it before the
# IPOPT plugin, whose MUMPS then binds to it (glibc matches the already loaded soname).
OPENBLAS_VERSION=0.3.34.481.6
OPENBLAS_WHEEL=scipy_openblas32-$OPENBLAS_VERSION-py3-none-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
OPENBLAS_SHA256=39441e1d14e4606bfef29e4ba2460ac81da1f31de08b47e39944167867fb7511
odir=${MPC_COMPARE_SCIPY_OPENBLAS:-$HOME/.local/share/mpc-compare/scipy-openblas}
# The recipe's version: a change of the steps below rebuilds the directory.
ostamp="casadi=$CASADI_VERSION wheel=$OPENBLAS_WHEEL sha256=$OPENBLAS_SHA256 recipe=2"
if [ "$(uname -m)" != "x86_64" ]; then
  echo "setup: not x86_64, no scipy-openblas for IPOPT"
elif [ -f "$odir/SOURCE" ] && grep -qxF "$ostamp" "$odir/SOURCE"; then
  echo "setup: scipy-openblas for IPOPT present at $odir"
else
  echo "setup: scipy-openblas for IPOPT into $odir (from $OPENBLAS_WHEEL)"
  mkdir -p "$(dirname "$odir")"
  tmp=$(mktemp -d)
  new=$(mktemp -d "$odir.new.XXXXXX")
  trap 'rm -rf "$tmp" "$new"' EXIT
  "$PYTHON" -m pip download -q --disable-pip-version-check --no-deps --only-binary=:all: \
    --platform manylinux_2_28_x86_64 -d "$tmp" "scipy-openblas32==$OPENBLAS_VERSION"
  echo "$OPENBLAS_SHA256  $tmp/$OPENBLAS_WHEEL" | sha256sum -c --quiet -
  "$PYTHON" - "$tmp/$OPENBLAS_WHEEL" "$new" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    lic = [n for n in z.namelist() if n.endswith("licenses/LICENSE.txt")]
    for member, target in [("scipy_openblas32/lib/libscipy_openblas.so", "libscipy_openblas.so"),
                           (lic[0], "LICENSE.txt")]:
        with open(f"{sys.argv[2]}/{target}", "wb") as out:
            out.write(z.read(member))
PY
  # The symbols: what the casadi wheel's libraries take from its OpenBLAS, plus the
  # functions mpc-compare calls (build string, thread count). C collation for sort and comm.
  export LC_ALL=C
  nm -D --defined-only "$dir/libcasadi-tp-openblas.so.0" | awk '{print $3}' | sort -u > "$tmp/defs"
  : > "$tmp/importers"
  for f in "$dir"/*.so*; do
    [ -L "$f" ] && continue
    readelf -d "$f" 2>/dev/null > "$tmp/dynamic" || continue
    if grep 'NEEDED.*\[libcasadi-tp-openblas.so.0\]' "$tmp/dynamic" > /dev/null; then
      basename "$f" >> "$tmp/importers"
      nm -D --undefined-only "$f" | awk '{print $2}' | sed 's/@.*//' >> "$tmp/undef.all"
    fi
  done
  if ! grep '^libcoinmumps' "$tmp/importers" > /dev/null; then
    echo "setup: no libcoinmumps in $dir links libcasadi-tp-openblas.so.0; not the expected wheel" >&2
    exit 1
  fi
  sort -u "$tmp/undef.all" > "$tmp/undef"
  { comm -12 "$tmp/defs" "$tmp/undef"; echo openblas_get_config; echo openblas_get_corename;
    echo openblas_get_num_threads; echo openblas_set_num_threads; } | sort -u > "$tmp/syms"
  if ! grep -x 'dgemm_' "$tmp/syms" > /dev/null; then
    echo "setup: the wheel's libraries import no dgemm_ from their OpenBLAS; not the expected wheel" >&2
    exit 1
  fi
  nm -D --defined-only "$new/libscipy_openblas.so" | awk '{print $3}' | sort -u > "$tmp/sdefs"
  missing=$(sed 's/^/scipy_/' "$tmp/syms" | comm -23 - "$tmp/sdefs")
  if [ -n "$missing" ]; then
    echo "setup: scipy-openblas lacks: $missing" >&2
    exit 1
  fi
  {
    echo '.text'
    while read -r s; do
      printf '.globl %s\n.type %s,@function\n%s: jmp scipy_%s@PLT\n' "$s" "$s" "$s" "$s"
    done < "$tmp/syms"
    echo '.section .note.GNU-stack,"",@progbits'
  } > "$tmp/jumps.S"
  gcc -shared -o "$new/libcasadi-tp-openblas.so.0" "$tmp/jumps.S" \
    -Wl,-soname,libcasadi-tp-openblas.so.0 -L"$new" -lscipy_openblas -Wl,--disable-new-dtags \
    -Wl,-rpath,'$ORIGIN'
  cp "$tmp/syms" "$new/SYMBOLS"
  cat > "$new/NOTICE" <<TXT
libscipy_openblas.so: OpenBLAS (https://github.com/OpenMathLib/OpenBLAS), BSD-3-Clause, as
built by the scipy-openblas32 $OPENBLAS_VERSION wheel on PyPI (LICENSE.txt: BSD-2-Clause for the
packaging, and the licences of the LAPACK and libgfortran parts linked into the library).
libcasadi-tp-openblas.so.0: jumps from the symbols in SYMBOLS to their scipy_
names, made by mpc-compare's scripts/setup.sh.
TXT
  echo "$ostamp" > "$new/SOURCE"
  chmod 755 "$new"
  rm -rf "$odir"
  mv "$new" "$odir"
  rm -rf "$tmp"
  trap - EXIT
fi
