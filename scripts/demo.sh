#!/usr/bin/env bash
# The whole pipeline on the embedded default corpus (`make demo`). Every stage writes under $DEMO_DIR.
set -euo pipefail
DEMO_DIR=${DEMO_DIR:-runs/demo}
BVH_DIR=/usr/share/assimp/models/BVH
mkdir -p "$DEMO_DIR"
export HF_HUB_OFFLINE=1

echo "== 1. representation: CMU 01_01 -> SOMA77 / UMR499 -> back, side by side"
if [ -f "$BVH_DIR/01_01.bvh" ]; then
    # the source on its own 31-joint skeleton (CMU units are 0.056444 m), and retargeted to SOMA77
    semoco-motion import "$BVH_DIR/01_01.bvh" --map none --raw --scale 0.056444 --out "$DEMO_DIR/cmu_01_01.source.npz"
    semoco-motion import "$BVH_DIR/01_01.bvh" --map cmu --out "$DEMO_DIR/cmu_01_01.npz"
    semoco-motion info "$DEMO_DIR/cmu_01_01.npz"
    semoco-motion umr encode "$DEMO_DIR/cmu_01_01.npz" --out "$DEMO_DIR/cmu_01_01.umr.npz"
    semoco-motion umr decode "$DEMO_DIR/cmu_01_01.umr.npz" --out "$DEMO_DIR/cmu_01_01.roundtrip.npz"
    semoco-motion render "$DEMO_DIR/cmu_01_01.source.npz" "$DEMO_DIR/cmu_01_01.npz" "$DEMO_DIR/cmu_01_01.roundtrip.npz" \
        --labels "CMU 01_01 (source BVH)" "retargeted to SOMA77" "UMR499 round trip" --title "CMU 01_01" \
        --out "$DEMO_DIR/cmu_01_01_roundtrip.gif"
else
    echo "NOTE: $BVH_DIR/01_01.bvh is absent (install the Debian package assimp-testmodels);"
    echo "      the real-data part of the demo is skipped."
fi
echo "demo outputs are in $DEMO_DIR"
