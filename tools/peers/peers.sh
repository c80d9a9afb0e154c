#!/usr/bin/env bash
# Time DAQP and quadprog (Python packages from the registry) on the same
# problem files as `tools qp bench`, in the same run, interleaved with our
# bench, and print medians and ratios against our active-set times.
#
#   tools/peers/peers.sh [DIR]          (default: the workspace's qp-problems/)
#   ROUNDS=3 REPEAT=51 tools/peers/peers.sh
#   PEERS_JSON=out.json tools/peers/peers.sh    (also write the figures)
#
# The venv is made here with `python3 -m venv` (in $PEERS_VENV, default
# $CARGO_TARGET_DIR/peers-venv) and filled with `pip install daqp quadprog
# osqp numpy` on first use.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
dir="${1:-${QP_PROBLEMS:-$root/qp-problems}}"
if [ ! -d "$dir" ]; then
    echo "peers.sh: problem directory $dir not found (give it as the first argument or set QP_PROBLEMS)" >&2
    exit 2
fi
target="${CARGO_TARGET_DIR:-$root/target}"
venv="${PEERS_VENV:-$target/peers-venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import daqp, quadprog, osqp, numpy" 2>/dev/null; then
    "$venv/bin/pip" install --quiet daqp quadprog osqp numpy
fi
(cd "$root" && CARGO_TARGET_DIR="$target" cargo build --release -p tools --quiet)
exec "$venv/bin/python" "$here/peers.py" --dir "$dir" --tools "$target/release/tools" \
    --rounds "${ROUNDS:-3}" --repeat "${REPEAT:-51}" ${PEERS_JSON:+--json "$PEERS_JSON"}
