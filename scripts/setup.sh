#!/usr/bin/env bash
# Installs what countertop's tests and recordings need on a fresh machine. Idempotent.
#  - the Rerun CLI of the same version as our `rerun` crate (0.36.3), from PyPI's rerun-sdk,
#    used by the tests (`rerun rrd verify`) and to look at recordings (`rerun run.rrd`);
#  - COLMAP (Debian's `colmap`, CPU): the COLMAP pose source and the tests of our COLMAP
#    readers against files the real binary writes;
#  - numpy and pycocotools (PyPI): countertop-detect's tests check AP against pycocotools and
#    a port of py-faster-rcnn's voc_eval;
#  - scikit-learn (PyPI), the reference the HMP plugin's linear SVM solver is tested against;
#  - nbconvert, ipykernel, pandas and matplotlib (PyPI): the notebooks under notebooks/ are
#    executed by a test;
#  - Chromium (Debian's `chromium`): the test of `countertop reproduce` renders its HTML report
#    in a real headless browser;
#  - torch 2.15.0 and torchvision 0.29.2 (PyPI): the AlexNet plugin's pretrained import is
#    checked against PyTorch, and the RPN plugin is benched against torchvision's RPN;
#  - mdbook 0.5.4 (crates.io, `cargo install`): builds the book under docs/ (`mdbook build docs`);
#  - a Rust toolchain is expected to be installed already (rustup; rustc >= 1.95).
set -euo pipefail
RERUN_VERSION=0.36.3

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: cargo not found; install Rust (https://rustup.rs), rustc >= 1.95" >&2
    exit 1
fi

# Install Debian package $1 (for $2) unless command $1 is there; the package lists are
# refreshed once, the first time one is needed.
APT_UPDATED=""
apt_install() {
    command -v "$1" >/dev/null 2>&1 && return 0
    echo "setup: installing $1 (Debian package; $2)"
    local sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        command -v sudo >/dev/null 2>&1 || {
            echo "setup: $1 is missing and this user cannot install Debian packages; install the '$1' package" >&2
            exit 1
        }
        sudo="sudo"
    fi
    export DEBIAN_FRONTEND=noninteractive
    if [ -z "$APT_UPDATED" ]; then $sudo apt-get update -qq; APT_UPDATED=1; fi
    $sudo apt-get install -y -qq --no-install-recommends "$1" >/dev/null
}
apt_install colmap "the COLMAP pose source and its tests"
apt_install chromium "renders reproduce's HTML report in a test"

have_rerun() {
    # The version is read whole, then matched: `rerun --version | grep -q` lets grep exit early,
    # and rerun then panics on the closed pipe (failing the check under pipefail).
    local v
    command -v rerun >/dev/null 2>&1 || return 1
    v="$(rerun --version 2>/dev/null || true)"
    [[ "$v" == *"$RERUN_VERSION"* ]]
}

if ! have_rerun; then
    echo "setup: installing rerun-sdk==$RERUN_VERSION (the rerun CLI)"
    python3 -m pip install --quiet --disable-pip-version-check "rerun-sdk==$RERUN_VERSION"
    hash -r
fi
if ! have_rerun; then
    # pip may have put the script where PATH does not look (user installs).
    for d in "$(python3 -m site --user-base 2>/dev/null)/bin" /usr/local/bin; do
        if [ -x "$d/rerun" ]; then export PATH="$d:$PATH"; fi
    done
fi
have_rerun || { echo "setup: the rerun CLI $RERUN_VERSION is not on PATH after installing rerun-sdk" >&2; exit 1; }
if ! python3 -c "import numpy, pycocotools.cocoeval" >/dev/null 2>&1; then
    echo "setup: installing numpy and pycocotools (reference AP for countertop-detect's tests)"
    python3 -m pip install --quiet --disable-pip-version-check numpy pycocotools
fi
python3 -c "import numpy, pycocotools.cocoeval" >/dev/null 2>&1 || {
    echo "setup: python3 cannot import numpy and pycocotools after installing them" >&2
    exit 1
}
if ! python3 -c "import sklearn" >/dev/null 2>&1; then
    echo "setup: installing scikit-learn (reference for the hmp_svm plugin's SVM tests)"
    python3 -m pip install --quiet --disable-pip-version-check scikit-learn
fi
python3 -c "import sklearn" >/dev/null 2>&1 || { echo "setup: python3 cannot import sklearn after installing scikit-learn" >&2; exit 1; }
if ! python3 -c "import nbconvert, ipykernel, pandas, matplotlib" >/dev/null 2>&1; then
    echo "setup: installing nbconvert, ipykernel, pandas and matplotlib (the notebooks' test)"
    python3 -m pip install --quiet --disable-pip-version-check nbconvert ipykernel pandas matplotlib
fi
python3 -c "import nbconvert, ipykernel, pandas, matplotlib" >/dev/null 2>&1 || {
    echo "setup: python3 cannot import nbconvert, ipykernel, pandas and matplotlib after installing them" >&2
    exit 1
}
# PyTorch CPU, the reference the AlexNet plugin's pretrained import is checked against (a
# forward pass on the same weights). PyPI's Linux wheel brings its CUDA libraries (about 3 GB),
# which it loads even on a machine without a GPU.
if ! python3 -c "import torch" >/dev/null 2>&1; then
    echo "setup: installing torch 2.15.0 (reference for the AlexNet plugin's pretrained import)"
    python3 -m pip install --quiet --disable-pip-version-check "torch==2.15.0"
fi
python3 -c "import torch" >/dev/null 2>&1 || { echo "setup: python3 cannot import torch after installing it" >&2; exit 1; }
# torchvision, the region proposal network's peer (`countertop bench rpn` and its test): 0.29.2
# is the newest on PyPI and runs on torch 2.15 (it asks for torch >= 2.14, so pip keeps ours).
if ! python3 -c "import torchvision" >/dev/null 2>&1; then
    echo "setup: installing torchvision 0.29.2 (the RPN plugin's peer)"
    python3 -m pip install --quiet --disable-pip-version-check "torchvision==0.29.2"
fi
python3 -c "import torchvision.ops" >/dev/null 2>&1 || { echo "setup: python3 cannot import torchvision after installing it" >&2; exit 1; }
# mdbook, the book's builder (docs/book.toml), without its default features (`serve`,
# `watch` and the book's search index: CI only builds the book, and the search index's HTML
# parser is most of mdbook's compile time), as a debug build (about half a release build's
# compile time; it builds this book in seconds all the same).
MDBOOK_VERSION=0.5.4
have_mdbook() {
    local v
    command -v mdbook >/dev/null 2>&1 || return 1
    v="$(mdbook --version 2>/dev/null || true)"
    [[ "$v" == *"$MDBOOK_VERSION"* ]]
}
if ! have_mdbook; then
    echo "setup: installing mdbook $MDBOOK_VERSION (cargo install; builds the book under docs/)"
    cargo install --quiet --locked --debug mdbook --version "$MDBOOK_VERSION" --no-default-features
    hash -r
fi
have_mdbook || { echo "setup: mdbook $MDBOOK_VERSION is not on PATH after cargo install (is ~/.cargo/bin on PATH?)" >&2; exit 1; }
# No usage analytics from test machines (and no banner in test output).
rerun analytics disable >/dev/null 2>&1 || true
rerun_version="$(rerun --version 2>/dev/null || true)"
colmap_version="$(colmap help 2>/dev/null || true)"
echo "setup: $(printf '%s\n' "$rerun_version" | head -n 1 | cut -d' ' -f1-2), $(printf '%s\n' "$colmap_version" | head -n 1 | cut -d' ' -f1-2), $(mdbook --version), $(cargo --version)"
