#!/usr/bin/env bash
# Regenerates the wall-clock figures of docs/results.md (issue 18): realtime runs at the
# thesis's 0.1 s period, each to its profile's threshold and 20 trials more (a stop rule in
# plant terms; a realtime run spends its plant time on the wall clock: 10-60 minutes each), the
# learner held to a share of one core by a cgroup CPU quota (benchmarks/cpu_share.py; needs
# root and cgroup v1's cpu controller). Up to ten runs at a time: each file records the
# learner's achieved intensity, the share it got and the deadline misses, which is the check
# that running beside the others did not cost it.
#   bash docs/results/realtime.sh      (resumes: a run whose JSON exists is skipped)
set -euo pipefail
out=${1:-docs/results/cpu-share}
common=(--after 20 --out "$out")
# Cart-pole IRAWC, 5 seeds, from a whole core down to 1 % of one.
python -m benchmarks.cpu_share --profiles cartpole-irawc --shares 100 30 10 --jobs 10 \
    --max-trials 300 --seeds 1 2 3 4 5 "${common[@]}"
python -m benchmarks.cpu_share --profiles cartpole-irawc --shares 3 1 --jobs 7 \
    --max-trials 300 --seeds 1 2 3 4 5 "${common[@]}"
python -m benchmarks.cpu_share --profiles cartpole-irawc --shares 2 --jobs 2 \
    --max-trials 300 --seeds 1 2 3 4 5 "${common[@]}"
# IRAWC(lambda) and SIRAWC, 5 seeds, a whole core (SIRAWC needs 549-735 trials in lockstep).
python -m benchmarks.cpu_share --profiles cartpole-irawc-lambda --shares 100 \
    --jobs 3 --max-trials 300 --seeds 1 2 3 4 5 "${common[@]}"
python -m benchmarks.cpu_share --profiles cartpole-sirawc --shares 100 \
    --jobs 5 --max-trials 1000 --seeds 1 2 3 4 5 "${common[@]}"
# (Seeds 2 and 5 of that line were cut at a session's end, after 859 and 709 trials, and
# continued from their recordings, the learner from its checkpoint, for the trials still owed:
#   python -m benchmarks.cpu_share --profiles cartpole-sirawc --shares 100 --seeds 5 \
#       --max-trials 1000 --resume /tmp/irl-share-.../share100-s5.mcap "${common[@]}"
# A run cut anew is continued the same way; one run anew needs no --resume.)
# Robot Weightlifting with ILRAWC, 3 seeds.
python -m benchmarks.cpu_share --profiles lift-ilrawc --shares 100 --jobs 3 --max-trials 1500 \
    --seeds 1 2 3 "${common[@]}"
python -m benchmarks.cpu_share --profiles lift-ilrawc --shares 3 --jobs 3 --max-trials 1500 \
    --seeds 1 2 3 "${common[@]}"
python -m benchmarks.cpu_share --report --out "$out" --lockstep docs/results/cartpole docs/results/lift
