#!/usr/bin/env bash
# Regenerates the Robot Weightlifting figures of docs/results.md (issue 4): every run in lockstep,
# one core each; then the table and the learning-curve PNG.
#   bash docs/results/lift.sh            (about 3 hours of CPU on this machine)
# Each run stops at the first 10-trial step-weighted average of 7.5 (the profiles' stop.average)
# or at its trial / wall-time cap. Lockstep runs are deterministic: a run reproduces its trials
# exactly unless a wall-time cap cuts it, which depends on the machine.
set -euo pipefail
out=${1:-docs/results}
irl train --profiles lift-ilrawc lift-ilrawc-lambda --seeds 1 2 3 --trials 3000 --duration 1500 \
    --jobs 2 --out "$out"
irl train --profiles lift-irawc --seeds 1 2 3 --trials 6000 --duration 2400 --jobs 2 --out "$out"
irl train --profiles lift-rawc --seeds 1 2 3 --trials 8000 --duration 1200 --jobs 2 --out "$out"
irl train --profiles lift-sirawc --seeds 1 2 3 --trials 6000 --duration 1500 --jobs 2 --out "$out"
irl results "$out"/lift-{ilrawc,ilrawc-lambda,irawc,sirawc,rawc}-seed?.json \
    --plot "$out"/lift-family.png --window 50
# The variance probe of IRAWC (docs/results.md): variance 50 instead of the profiles' 25.
irl train --profiles lift-irawc --seeds 1 2 3 --trials 3000 --duration 900 --jobs 2 \
    --set distribution.variance=50 --set run_id=lift-irawc-variance50 --out "$out"
for v in 10 100; do
    irl train --profiles lift-irawc --seeds 1 --trials 3000 --duration 900 \
        --set distribution.variance=$v --set run_id=lift-irawc-variance$v --out "$out"
done
irl results "$out"/lift-irawc-seed?.json "$out"/lift-irawc-variance*-seed?.json
