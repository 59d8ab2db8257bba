#!/usr/bin/env bash
# Regenerates the Narendra's MIMO figures of docs/results.md (issue 4): every run in lockstep, one
# core each; then the tables, the learning-curve PNG, the robustness table (7.4.3) and the
# decomposition of IRAWC's during-learning average.
#   bash docs/results/mimo.sh            (about 3 hours of CPU on this machine)
# IRAWC runs its 200 trials (7.4.3 reports its average after 200); RAWC and SIRAWC run until a
# 10-trial step-weighted average of -0.115 or their cap (RAWC 10 000 trials, where the thesis
# stopped; SIRAWC 45 min of wall time, which depends on the machine).
set -euo pipefail
out=${1:-docs/results}
irl train --profiles mimo-irawc --seeds 1 2 3 --trials 200 --until off --jobs 2 --out "$out"
irl train --profiles mimo-rawc --seeds 1 2 3 --trials 10000 --until -0.115 --jobs 2 --out "$out"
irl train --profiles mimo-sirawc --seeds 1 2 3 --trials 10000 --until -0.115 --duration 2700 \
    --jobs 2 --out "$out"
for t in -0.129 -0.115; do
    irl results "$out"/mimo-{irawc,sirawc,rawc}-seed?.json --threshold "$t"
done
irl results "$out"/mimo-{irawc,sirawc,rawc}-seed?.json --plot "$out"/mimo-family.png
irl evaluate mimo-robustness "$out"/mimo-irawc-seed?.weights.json
irl evaluate mimo-gap "$out"/mimo-irawc-seed?.weights.json
