#!/usr/bin/env bash
# One-step set-up of a fresh Debian/Ubuntu machine for fbmsweep: MPICH and parallel HDF5 from
# the distribution (and munge and Slurm, for the tests of the batch script), a .venv/ in the
# repository root with mpi4py and h5py built from source against them, and the project
# installed editable with its test extras. Open MPI and its parallel HDF5 too, with a second
# environment, .venv-openmpi/, built the same way against them: the tests run campaigns
# under both MPI libraries (tests/test_openmpi.py). The alternatives that installing Open MPI
# switches (mpirun, mpicc, headers, h5pcc) are put back: MPICH stays the system's MPI.
#
# Idempotent: every step first checks whether it is already done, so a second run takes a few
# seconds. pip keeps its wheel cache, so rebuilding .venv/ from scratch is fast too
# (.venv-openmpi/ builds mpi4py and h5py afresh: pip's cache cannot tell the two MPIs apart).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$here"
venv="$here/.venv"
py="$venv/bin/python"
hdf5_base=/usr/lib/$(uname -m)-linux-gnu/hdf5     # .../mpich and .../openmpi

say() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }
die() { printf '\033[1;31m[setup] FAILED:\033[0m %s\n' "$*" >&2; exit 1; }

# --- system packages --------------------------------------------------------------------
# munge and Slurm: the tests of jobs/slurm.sbatch start a private single-node cluster.
required=(mpich libmpich-dev libhdf5-mpich-dev pkg-config munge slurmctld slurmd slurm-client)
# Open MPI: the tests run campaigns under it too. Without root it may be left out: the
# environment .venv-openmpi/ is then not made, and its tests skip.
optional=(openmpi-bin libopenmpi-dev libhdf5-openmpi-dev)
not_installed() {
    local p
    for p in "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || echo "$p"
    done
}
missing=($(not_installed "${required[@]}"))
missing_optional=($(not_installed "${optional[@]}"))
sudo=""
if [ $((${#missing[@]} + ${#missing_optional[@]})) -gt 0 ] && [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then
        sudo=sudo
    elif [ ${#missing[@]} -gt 0 ]; then
        die "need root (or sudo) to apt-get install ${missing[*]}; see README 'Without root'"
    else
        say "no root (or sudo) to install ${missing_optional[*]}: no .venv-openmpi/, its tests skip"
        missing_optional=()
    fi
fi
missing+=("${missing_optional[@]}")
if [ ${#missing[@]} -gt 0 ]; then
    say "installing system packages: ${missing[*]}"
    alternatives_before=$(update-alternatives --get-selections 2>/dev/null || true)
    $sudo apt-get update -qq || die "apt-get update failed"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends \
        "${missing[@]}" >/dev/null || die "apt-get install ${missing[*]} failed"
    # Installing Open MPI makes its alternatives the system's (higher priority: mpirun,
    # mpiexec, mpicc, its headers and libmpi.so, h5pcc): each that now points into Open MPI
    # goes back to what it was, or to MPICH's where it is new. One that pointed into Open
    # MPI before is left, as someone chose it.
    update-alternatives --get-selections | while read -r name _ value; do
        case "$value" in *openmpi*) ;; *) continue ;; esac
        old=$(awk -v n="$name" '$1 == n { print $3 }' <<<"$alternatives_before")
        case "$old" in *openmpi*) continue ;; esac
        [ -n "$old" ] || old=$(update-alternatives --list "$name" | grep -m1 mpich || true)
        [ -n "$old" ] && [ -e "$old" ] || continue
        $sudo update-alternatives --quiet --set "$name" "$old" \
            || die "update-alternatives --set $name $old failed"
    done
fi
flavours=(mpich)
if [ -z "$(not_installed "${optional[@]}")" ]; then
    flavours+=(openmpi)
fi
for flavour in "${flavours[@]}"; do
    command -v "mpicc.$flavour" >/dev/null || die "mpicc.$flavour not found after installing it"
    [ -f "$hdf5_base/$flavour/include/hdf5.h" ] \
        || die "parallel HDF5 headers not found under $hdf5_base/$flavour"
done

# --- virtual environments ---------------------------------------------------------------
# make_venv DIR FLAVOUR LIBRARY: a venv at DIR with mpi4py and h5py built from source against
# Debian's FLAVOUR (mpich, openmpi) of MPI and of parallel HDF5, whose MPI.Get_library_version
# starts with LIBRARY. install_project DIR then installs this project in it, editable, with its
# test extras: not side by side with another, as both would write the same build metadata here.
vpip() { "$vpy" -m pip --disable-pip-version-check -q "$@"; }
vhas() { "$vpy" -c "$1" >/dev/null 2>&1; }
make_venv() {
    local dir=$1 flavour=$2 library=$3
    local vpy="$dir/bin/python" mpicc="mpicc.$flavour" h5dir="$hdf5_base/$flavour" cache=()
    # pip caches the wheels it builds by name and version alone: a wheel built against one MPI
    # would be reused for the other. MPICH's builds use the cache, Open MPI's never do.
    [ "$flavour" = mpich ] || cache=(--no-cache-dir)
    if [ ! -x "$vpy" ]; then
        say "creating $dir"
        python3 -m venv "$dir" || die "python3 -m venv failed (on Debian: apt-get install python3-venv)"
    fi
    if ! vhas "import setuptools, sys; sys.exit(int(setuptools.__version__.split('.')[0]) < 70)"; then
        say "upgrading pip, setuptools, wheel in $dir"
        vpip install -U pip setuptools wheel
    fi
    # Build requirements of mpi4py and h5py, installed first: both build without isolation.
    vhas "import Cython, pkgconfig, numpy" || vpip install "cython>=3" pkgconfig numpy
    # mpi4py from source: the binary wheel bundles an MPI that does not talk to Debian's.
    if ! vhas "from mpi4py import MPI; import sys; sys.exit(not MPI.Get_library_version().startswith('$library'))"; then
        say "building mpi4py against Debian's $library in $dir (first time: about 2 minutes)"
        MPICC=$mpicc vpip install "${cache[@]}" --no-binary=mpi4py --no-build-isolation --force-reinstall \
            --no-deps mpi4py || die "building mpi4py against $library failed"
    fi
    # h5py from source against the same MPI's build of HDF5, so that the mpio driver exists.
    if ! vhas "import h5py, sys; sys.exit(not h5py.get_config().mpi)"; then
        say "building h5py against $library's parallel HDF5 in $dir (first time: a few minutes)"
        CC=$mpicc HDF5_MPI=ON HDF5_DIR="$h5dir" vpip install "${cache[@]}" --no-binary=h5py \
            --no-build-isolation --force-reinstall --no-deps h5py \
            || die "building h5py against $h5dir failed"
    fi
    vhas "import h5py, sys; sys.exit(not h5py.get_config().mpi)" \
        || die "h5py in $dir is not built with MPI (h5py.get_config().mpi is False)"
}
install_project() {
    local dir=$1
    local vpy="$dir/bin/python" stamp="$dir/.fbmsweep-installed"
    # Re-run when pyproject.toml changes.
    if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || ! vhas "import sim"; then
        say "installing fbmsweep (editable) with test extras in $dir"
        vpip install --no-build-isolation -e ".[test]" || die "pip install -e .[test] failed in $dir"
        touch "$stamp"
    fi
}
if [ ${#flavours[@]} -lt 2 ]; then
    make_venv "$venv" mpich MPICH
else
    # The two build side by side: each build runs one compiler at a time. On a fresh machine
    # of two cores (no pip cache, the system packages there) both took 396 s against 735 s
    # one after the other. Open MPI's lines go to a log, shown once it is done (its last
    # lines, and where it is, if it failed).
    log="$here/.venv-openmpi-setup.log"
    make_venv "$here/.venv-openmpi" openmpi "Open MPI" >"$log" 2>&1 &
    other=$!
    trap 'kill "$other" 2>/dev/null || true' EXIT
    make_venv "$venv" mpich MPICH
    if ! wait "$other"; then
        tail -n 30 "$log" >&2
        die "building .venv-openmpi/ failed (its whole log: $log)"
    fi
    trap - EXIT
    cat "$log"
    rm -f "$log"
fi
install_project "$venv"
[ ${#flavours[@]} -lt 2 ] || install_project "$here/.venv-openmpi"

# --- checks -----------------------------------------------------------------------------
# check_world PYTHON MPIEXEC [FLAG ...]: a 3-rank job of PYTHON under MPIEXEC sees 3 ranks.
# Rank 0 alone prints: the ranks' output streams interleave, even within a line.
check_world() {
    local vpy=$1 out
    shift
    out=$(timeout 120 "$@" -n 3 "$vpy" -c \
        "from mpi4py import MPI; c = MPI.COMM_WORLD; n = c.allreduce(1); c.rank or print(n)" 2>&1) \
        || die "a 3-rank '$* -n 3' test job failed: $out"
    [ "$(echo "$out" | tr -d '[:space:]')" = "3" ] \
        || die "a 3-rank '$* -n 3' did not see 3 ranks, it printed: $out"
    say "ready: $("$vpy" -c 'import sys, numpy, numba, h5py, mpi4py; from mpi4py import MPI; from campaign.cluster import library_name; print(f"{sys.prefix}: numpy {numpy.__version__}, numba {numba.__version__}, h5py {h5py.__version__} (mpi), mpi4py {mpi4py.__version__}, {library_name(MPI.Get_library_version())}")' 2>&1)"
}
check_world "$py" mpiexec.mpich
as_root=()
[ "$(id -u)" -ne 0 ] || as_root=(--allow-run-as-root)       # Open MPI refuses root otherwise
[ ${#flavours[@]} -lt 2 ] \
    || check_world "$here/.venv-openmpi/bin/python" mpiexec.openmpi --oversubscribe "${as_root[@]}"
