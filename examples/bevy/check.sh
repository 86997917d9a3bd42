#!/usr/bin/env bash
# Builds the bevy example in its own target folder (bevy is large: the kasumi workspace and its
# CI never build it) and runs it headless on whatever adapter bevy finds (lavapipe on a machine
# without a GPU): once with the cloud and once without, then checks that
#   - the stages ran as the script says (first frame both passes, a camera move the view pass
#     only, a sun move both, a still frame neither and no upload),
#   - both images were written and the cloud changed most of the middle of the film.
# Usage: examples/bevy/check.sh [OUT.png]   (default examples/bevy/target/kasumi-bevy.png)
set -euo pipefail
cd "$(dirname "$0")"
toolchain=$(sed -n 's/^channel = "\(.*\)"/\1/p' rust-toolchain.toml)
if ! rustup toolchain list | grep -q "^$toolchain"; then
    rustup toolchain install "$toolchain" --profile minimal
fi
out=${1:-target/kasumi-bevy.png}
bare=target/kasumi-bevy-without-cloud.png
start=$(date +%s)
cargo build --release --locked
echo "check.sh: built in $(( $(date +%s) - start )) s"

run() {
    local log=$1
    shift
    # bevy logs to stderr; the kasumi lines are what is checked.
    timeout 600 ./target/release/kasumi-bevy "$@" > "$log" 2>&1 || { cat "$log"; echo "check.sh: the run failed"; exit 1; }
}
start=$(date +%s)
run target/without.log --headless "$bare" --no-cloud
run target/with.log --headless "$out" --compare-with "$bare"
echo "check.sh: ran in $(( $(date +%s) - start )) s"
grep -i "kasumi\|adapterinfo" target/with.log

expect() {
    grep -q "$1" target/with.log || { echo "check.sh: no frame with '$1'"; exit 1; }
}
expect "light pass ran, view pass ran, [0-9]* splats uploaded"
expect "light pass kept, view pass ran, [0-9]* splats uploaded"
expect "light pass kept, view pass kept, stream kept"
test -s "$out" && test -s "$bare" || { echo "check.sh: an image is missing"; exit 1; }
share=$(sed -n 's/.*kasumi: \([0-9.]*\)% of the middle third differs.*/\1/p' target/with.log)
echo "check.sh: the cloud changes ${share:-no}% of the film's middle third"
# The cloud fills most of the middle third of the film.
awk -v s="${share:-0}" 'BEGIN { if (s < 40) { print "check.sh: the cloud does not show"; exit 1 } }'
echo "check.sh: ok, wrote $out"
