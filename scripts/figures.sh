#!/bin/sh
# Regenerates the README's figures in docs/figures/ (SVG) from fresh runs of the
# release build: Case 1 for both inertia readings and Case 2 (`deltacell sim`,
# seed 1, the three controllers), and a short realtime run of
# configs/case1-realtime.toml (10 iterations per controller, ~25 s) for the loop
# timing. Run from anywhere:
#
#     sh scripts/figures.sh
#
# Each figure is `deltacell plot <run folder>` output, copied under a name that
# says which run it is from; the run folders themselves are temporary.
set -eu
cd "$(dirname "$0")/.."
cargo build --release --quiet
exe=target/release/deltacell
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p docs/figures

# A run that stops early (Case 2's PD-ILC leaves the workspace: exit 1) keeps its
# completed iterations on disk, and its figures are drawn all the same.
ran() { "$@" >/dev/null || [ $? -eq 1 ]; }

for case in case1 case1-arm-only case2; do
    ran "$exe" sim "configs/$case.toml" --out "$tmp/$case"
    "$exe" plot "$tmp/$case" >/dev/null
    cp "$tmp/$case/figures/errors.svg" "docs/figures/$case-errors.svg"
done
cp "$tmp/case1/figures/tracking-mbilc.svg" docs/figures/case1-tracking-mbilc.svg

ran "$exe" run configs/case1-realtime.toml --iterations 10 --out "$tmp/realtime"
"$exe" plot "$tmp/realtime" >/dev/null
for f in period_jitter round_trip_cdf; do
    cp "$tmp/realtime/figures/$f.svg" "docs/figures/case1-realtime-$f.svg"
done
ls -l docs/figures
