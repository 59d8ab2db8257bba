#!/usr/bin/env bash
# Regenerates the Cart-Pole family figures of docs/results.md: every run in lockstep on the
# profiles' backend (numba, the compiled core), two at a time on the two cores; then the
# tables and the learning-curve PNG.
#   bash docs/results/family.sh [OUT]      (444 s of wall time on this machine, 2026-12-15)
# Every stop is in plant terms, never wall time, so a run reproduces its trials exactly
# whatever the machine's load: IRAWC and IRAWC(lambda) run 300 trials (--until off); the
# slower members stop at the first 10-trial step-weighted average of 0.75 or at a trial cap
# well past the thesis's count (RAWC 2000, RAWC(lambda) 1500, SIRAWC 750, SIRAWC(lambda) 650;
# the ACDs have none).
set -euo pipefail
out=${1:-docs/results}
irl train --profiles cartpole-irawc cartpole-irawc-lambda --seeds 1 2 3 --trials 300 \
    --until off --jobs 2 --out "$out"
irl train --profiles cartpole-sirawc cartpole-sirawc-lambda --seeds 1 2 3 --trials 3000 \
    --until 0.75 --jobs 2 --out "$out"
irl train --profiles cartpole-rawc cartpole-rawc-lambda --seeds 1 2 3 --trials 6000 \
    --until 0.75 --jobs 2 --out "$out"
irl train --profiles cartpole-olmhdp cartpole-adhdp --seeds 1 2 3 --trials 10000 \
    --until 0.75 --jobs 2 --out "$out"
irl results "$out"/cartpole-{irawc,irawc-lambda,sirawc,sirawc-lambda,rawc,rawc-lambda,olmhdp,adhdp}-seed?.json \
    --plot "$out"/cartpole-family.png
