#!/bin/sh
# Regenerates the README's figures in docs/figures/ (SVG) from fresh runs of the
# release build: Case 1 and Case 2 in the fitted reading (case1.toml,
# case2.toml), in delta-model.md's (case1-delta-model.toml, case2-delta-model.toml)
# and arm only (`deltacell sim`, seed 1, the three controllers), the profiles of
# `deltacell fit configs/case1.toml` (about 10 minutes), and a short realtime run of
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

# A realtime run that stops early keeps its completed iterations on disk, and its
# figures are drawn all the same (a diverging controller in `sim` is a result:
# exit 0).
ran() { "$@" >/dev/null || [ $? -eq 1 ]; }

for case in case1 case2 case1-delta-model case2-delta-model case1-arm-only; do
    "$exe" sim "configs/$case.toml" --out "$tmp/$case" >/dev/null
    "$exe" plot "$tmp/$case" >/dev/null
    cp "$tmp/$case/figures/errors.svg" "docs/figures/$case-errors.svg"
done
cp "$tmp/case1/figures/tracking-mbilc.svg" docs/figures/case1-tracking-mbilc.svg

"$exe" fit configs/case1.toml --out "$tmp/fit" >/dev/null
cp "$tmp/fit/profiles.svg" docs/figures/fit-profiles.svg

ran "$exe" run configs/case1-realtime.toml --iterations 10 --out "$tmp/realtime"
"$exe" plot "$tmp/realtime" >/dev/null
for f in period_jitter round_trip_cdf; do
    cp "$tmp/realtime/figures/$f.svg" "docs/figures/case1-realtime-$f.svg"
done
ls -l docs/figures
