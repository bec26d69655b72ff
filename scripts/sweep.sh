#!/usr/bin/env bash
# Rate against face-region PSNR through the whole chain (encode | decode --reference).
#   scripts/sweep.sh [SEQUENCES] [RATES]     (run from the workspace root, after
#   cargo build --release -p facecodec-encoder -p facecodec-decoder)
# SEQUENCES: names in $FACECODEC_SHARED/data/sequences (default: all six);
# RATES: bit/s (default 300 600 1000 2000 20000). Writes streams, decoded video and
# stats JSON to ${OUT:-sweep/}, one line per run on stdout.
set -euo pipefail
bin=target/release
shared=${FACECODEC_SHARED:-../shared}
out=${OUT:-sweep}
seqs=${1:-"carphone_qcif miss_am_qcif akiyo_cif grid_bbaf2n deadline_qcif foreman_cif"}
rates=${2:-"300 600 1000 2000 20000"}
mkdir -p "$out"
for s in $seqs; do
  for r in $rates; do
    in="$shared/data/sequences/$s.y4m"
    "$bin/encode" "$in" --bitrate "$r" --stats "$out/enc_${s}_$r.json" -o "$out/${s}_$r.fcdc" -q 2>/dev/null
    "$bin/decode" "$out/${s}_$r.fcdc" --reference "$in" --stats "$out/dec_${s}_$r.json" -o "$out/${s}_$r.y4m" -q 2>/dev/null
    python3 - "$out" "$s" "$r" <<'PY'
import json, sys
out, s, r = sys.argv[1:]
e = json.load(open(f"{out}/enc_{s}_{r}.json"))
d = json.load(open(f"{out}/dec_{s}_{r}.json"))
q = d.get('quality') or {}
print(f"{s:14s} {r:>5s} param {e['parameter_bitrate_bps']:7.0f} bit/s  texture {e['texture_bytes']:5d} B  "
      f"after it {e.get('after_texture_bitrate_bps', float('nan')):7.0f} bit/s  total {e['total_bitrate_bps']:7.0f} bit/s  "
      f"face {d.get('face_psnr_db', float('nan')):6.2f} dB  frame {d.get('frame_psnr_db', float('nan')):6.2f} dB  "
      f"<15 dB {q.get('face_frames_below_15_db', 0)}/{q.get('face_psnr_frames', 0)}  "
      f"windows over {e['window_violations']}/{e.get('window_10s_violations', 0)}")
PY
  done
done
