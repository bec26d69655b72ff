#!/usr/bin/env bash
# Rate against face-region PSNR through the whole chain (encode | decode --reference).
#   scripts/sweep.sh [SEQUENCES] [RATES]     (run from the workspace root, after
#   cargo build --release -p facecodec-encoder -p facecodec-decoder)
# SEQUENCES: names in $FACECODEC_SHARED/data/sequences (default: the four test ones);
# RATES: bit/s (default 300 600 1000 2000 20000). Writes streams, decoded video and
# stats JSON to ${OUT:-sweep/}, one line per run on stdout.
set -euo pipefail
bin=target/release
shared=${FACECODEC_SHARED:-../shared}
out=${OUT:-sweep}
seqs=${1:-"carphone_qcif miss_am_qcif akiyo_cif grid_bbaf2n"}
rates=${2:-"300 600 1000 2000 20000"}
mkdir -p "$out"
for s in $seqs; do
  for r in $rates; do
    in="$shared/data/sequences/$s.y4m"
    "$bin/encode" "$in" --bitrate "$r" --stats "$out/enc_${s}_$r.json" -o "$out/${s}_$r.fcdc" 2>/dev/null
    "$bin/decode" "$out/${s}_$r.fcdc" --reference "$in" --stats "$out/dec_${s}_$r.json" -o "$out/${s}_$r.y4m" 2>/dev/null
    python3 - "$out" "$s" "$r" <<'PY'
import json, sys
out, s, r = sys.argv[1:]
e = json.load(open(f"{out}/enc_{s}_{r}.json"))
d = json.load(open(f"{out}/dec_{s}_{r}.json"))
print(f"{s:14s} {r:>5s} param {e['parameter_bitrate_bps']:7.0f} bit/s  texture {e['texture_bytes']:5d} B  "
      f"total {e['total_bitrate_bps']:7.0f} bit/s  face {d.get('face_psnr_db', float('nan')):6.2f} dB  "
      f"frame {d.get('frame_psnr_db', float('nan')):6.2f} dB  windows over {e['window_violations']}")
PY
  done
done
