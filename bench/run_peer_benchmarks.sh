#!/usr/bin/env bash
# Reproduces bench/PEER_RESULTS.md: makes the separate peer venv (pterasoftware 5.1.0,
# never installed into the project's .venv), then runs each peer case once, timed.
# Logs go to bench/out/ (git-ignored). Run from the repository root.
set -euo pipefail
cd "$(dirname "$0")/.."
PEER=bench/.peer-venv
if [ ! -x "$PEER/bin/python" ]; then
  python3.11 -m venv "$PEER"
  "$PEER/bin/pip" install -q pterasoftware==5.1.0
fi
PY=$PEER/bin/python
OUT=bench/out
mkdir -p "$OUT"
date -u | tee "$OUT/peer_date.txt"
# Cold run: remove pterasoftware's numba on-disk cache (its kernels use cache=True) so
# this run includes the JIT compile; the second 8x16 run then loads the cache.
SITE=$("$PY" -c 'import pathlib, pterasoftware; print(pathlib.Path(pterasoftware.__file__).parent)')
find "$SITE" -name '*.nbi' -delete -o -name '*.nbc' -delete
run() { local tag=$1; shift; { time "$PY" "$@" ; } > "$OUT/peer_$tag.log" 2>&1; tail -n 40 "$OUT/peer_$tag.log"; }
run flapping_8x16_cold bench/peer_pterasoftware_flapping.py --mesh 8x16 --json "$OUT/peer_flapping_8x16_cold.json"
run flapping_8x16_warm bench/peer_pterasoftware_flapping.py --mesh 8x16 --json "$OUT/peer_flapping_8x16_warm.json"
run flapping_4x8 bench/peer_pterasoftware_flapping.py --mesh 4x8 --json "$OUT/peer_flapping_4x8.json"
run flapping_12x24 bench/peer_pterasoftware_flapping.py --mesh 12x24 --json "$OUT/peer_flapping_12x24.json"
run glider bench/peer_pterasoftware_glider.py --json "$OUT/peer_glider.json"
