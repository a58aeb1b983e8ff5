#!/usr/bin/env bash
# Test-only peer: aniposelib 0.7.2, installed without its declared opencv-contrib-python
# (which clashes with opencv-python-headless) and pinned to the numpy already installed.
# The runtime never imports it; tests use it as an independent reference.
# Usage: install_peers.sh BIN [CONSTRAINTS]: with a constraints file, its versions are used.
set -eu
BIN=$1
CONSTRAIN=()
if [ $# -ge 2 ]; then CONSTRAIN=(-c "$2"); fi
npv=$("$BIN/python" -c 'import numpy; print(numpy.__version__)')
"$BIN/pip" install -q --no-deps aniposelib==0.7.2
"$BIN/pip" install -q "${CONSTRAIN[@]}" numba pandas toml tqdm "numpy==$npv"
"$BIN/python" -c 'import aniposelib.cameras'
