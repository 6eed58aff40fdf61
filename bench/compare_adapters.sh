#!/bin/bash
# The cross-adapter check of the reliability issue, on what bench/device_check.sh brought
# back from a real GPU: each of its renders made again here on lavapipe with the same
# options, and both compared (examples/exr_diff.rs), along with the GPU's own two runs of
# each (which must be bit-identical). Prints a markdown table for RELIABILITY.md.
#
#     bash bench/compare_adapters.sh FILES_AT/device_check.tar.gz [LAVAPIPE_ADAPTER]
set -eu -o pipefail
TAR=${1:?usage: compare_adapters.sh device_check.tar.gz [adapter]}
HERE_ADAPTER=${2:-llvmpipe}
cargo build --release --example exr_diff --quiet
cargo build --release --quiet
BIN=target/release/gpurad
DIFF=target/release/examples/exr_diff
W=$(mktemp -d)
tar -xzf "$TAR" -C "$W"
R=$W/results
echo "| render | options | GPU run a = run b | GPU against $HERE_ADAPTER: max / peak | RMSE / mean | pixels > 1 % of peak |"
echo "|---|---|---|---:|---:|---:|"
while read -r name scene rest; do
    if [ ! -f "$R/$name.a.exr" ] || [ ! -f "$R/$name.b.exr" ]; then
        echo "| $name | \`$rest\` | missing: the GPU's run failed or timed out (device_check.log) | | | |"
        continue
    fi
    # shellcheck disable=SC2086 # the recorded options, word by word
    "$BIN" --adapter "$HERE_ADAPTER" "$scene" --out "$W/$name.here.exr" --quiet $rest < /dev/null
    same=$("$DIFF" "$R/$name.a.exr" "$R/$name.b.exr" < /dev/null)
    cross=$("$DIFF" "$R/$name.a.exr" "$W/$name.here.exr" < /dev/null)
    python3 - "$name" "$rest" "$same" "$cross" <<'PY'
import json, sys
name, rest, same, cross = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
print(f"| {name} | `{rest}` | {'bit-identical' if same['identical'] else 'differ: max ' + format(same['max_abs'], '.2e')} "
      f"| {cross['max_rel_peak']:.2e} | {cross['rmse_rel_mean']:.2e} | {cross['over_1pct_peak']} of {cross['pixels']} |")
PY
done < "$R/renders.txt"
echo
echo "The GPU's machine: $(tr '\n' ' ' < "$R/machine.txt")"
rm -rf "$W"
