#!/usr/bin/env bash
# A refactor's regression check: track the demo scene, nine simulated campus test scenes and the
# MOT15 sequences that ship detections, with the default options and with
# `--no-phones --no-stitch`, and write the sha256 of every tracks.txt / tracks.csv to
# OUT/digest.txt. Run it before and after a change and diff the two digests:
#
#   bash benchmarks/outputs_check.sh /tmp/before     # on the old commit
#   bash benchmarks/outputs_check.sh /tmp/after      # on the new one
#   diff /tmp/before/digest.txt /tmp/after/digest.txt && echo identical
#
# MOT15 is read from ../shared/data (skipped, saying so, when it is absent).
set -euo pipefail
OUT=${1:?usage: outputs_check.sh OUT}
BIN=${BIN:-.venv/bin}
MOT15=${MOT15:-../shared/data/MOT15/train}
mkdir -p "$OUT"
"$BIN/trackfuse" demo --out "$OUT/demo" --no-video > "$OUT/demo.log"
[ -d "$OUT/corpus/test" ] || "$BIN/trackfuse" simulate-corpus "$OUT/corpus" --split test --n 9 \
    --preset campus --frames 600 > /dev/null
for opts in "default" "--no-phones --no-stitch"; do
    tag=${opts// /_}
    flags=${opts/default/}
    # shellcheck disable=SC2086
    "$BIN/trackfuse" track "$OUT"/corpus/test/campus-* --out "$OUT/campus/$tag" $flags \
        --no-progress > "$OUT/campus-$tag.log"
    if [ -d "$MOT15" ]; then
        seqs=$(for d in "$MOT15"/*/; do [ -f "$d/det/det.txt" ] && echo "${d%/}"; done)
        # shellcheck disable=SC2086
        "$BIN/trackfuse" track $seqs --out "$OUT/mot15/$tag" $flags --no-progress \
            > "$OUT/mot15-$tag.log"
    else
        echo "no $MOT15: MOT15 skipped" >&2
    fi
done
(cd "$OUT" && find demo campus mot15 -name 'tracks.txt' -o -name 'tracks.csv' 2>/dev/null \
    | sort | xargs sha256sum) > "$OUT/digest.txt"
echo "$(wc -l < "$OUT/digest.txt") files hashed -> $OUT/digest.txt"
