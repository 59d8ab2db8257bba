#!/usr/bin/env bash
# Regenerates the Cart-Pole family figures of docs/results.md (issue 3): every run in lockstep,
# two at a time on the two cores; then the tables and the learning-curve PNG.
#   bash docs/results/family.sh            (about 4 hours of CPU on this machine)
# Runs stop at the first 10-trial step-weighted average of 0.75 (the slow members, which get
# there after trial 300) or after 300 trials (IRAWC, IRAWC(lambda): --until off), each capped in
# wall time where noted. Lockstep runs are deterministic: a run reproduces its trials exactly,
# except where a wall-time cap cuts it (AD-HDP, SIRAWC(lambda)), which depends on the machine.
set -euo pipefail
out=${1:-docs/results}
irl train --profiles cartpole-irawc cartpole-irawc-lambda --seeds 1 2 3 --trials 300 \
    --until off --jobs 2 --out "$out"
irl train --profiles cartpole-rawc cartpole-rawc-lambda --seeds 1 2 3 --trials 20000 \
    --until 0.75 --duration 1800 --jobs 2 --out "$out"
irl train --profiles cartpole-sirawc cartpole-sirawc-lambda --seeds 1 2 3 --trials 20000 \
    --until 0.75 --duration 1200 --jobs 2 --out "$out"
irl train --profiles cartpole-olmhdp cartpole-adhdp --seeds 1 2 3 --trials 50000 \
    --until 0.75 --duration 600 --jobs 2 --out "$out"
irl results "$out"/cartpole-{irawc,irawc-lambda,sirawc,sirawc-lambda,rawc,rawc-lambda,olmhdp,adhdp}-seed?.json \
    --plot "$out"/cartpole-family.png
