#!/usr/bin/env bash
# docs/results.md, "Against SAC" (issue 14): SB3's SAC, the thesis's IRAWC and every attempt to
# beat SAC, 5 seeds each, through benchmarks/against_sac.py's one protocol (300 learning trials,
# then 100 greedy ones). A run whose file is in the folder is read, not run again, so this
# script resumes; the last command prints the one table of everything there and draws it.
#   bash docs/results/against-sac.sh   # SAC: about 17 min of a core a seed; ours: 2-3 min a run
set -euo pipefail
cd "$(dirname "$0")/../.."
H="python -m benchmarks.against_sac --seeds 1 2 3 4 5 --trials 300 --greedy 100"
OUT=docs/results/against-sac
export IRL_PROGRESS=0

# SAC (SB3's defaults, gamma 0.95) and the thesis's IRAWC profile.
$H --profiles cartpole-irawc --out $OUT
# The attempts: each is the IRAWC profile with overrides, named cartpole-irawc+<tag>.
BIG=(--set algorithm.hidden_actor=40 --set algorithm.hidden_critic=80)
ANNEAL=(--set "distribution.anneal={final=0.25, from_average=0.5, to_average=0.85}")
$H --no-sac --out $OUT --tag big "${BIG[@]}"
$H --no-sac --out $OUT --tag big-anneal "${BIG[@]}" "${ANNEAL[@]}"
$H --no-sac --out $OUT --tag big-fast-anneal "${BIG[@]}" "${ANNEAL[@]}" \
  --set algorithm.beta_actor=2e-3 --set algorithm.beta_critic=2e-3

python -m benchmarks.against_sac --report --out $OUT --plot $OUT/against-sac.png

# The screen before them: seed 1 alone, one change at a time (docs/results.md lists them).
S="python -m benchmarks.against_sac --no-sac --seeds 1 --trials 300 --greedy 100"
SO=$OUT/screen
an() { echo "distribution.anneal={final=$1, from_average=$2, to_average=$3${4:-}}"; }
$S --out $SO --tag base --set algorithm.minibatch=1  # the profile's own value: no change
$S --out $SO --tag a1 --set "$(an 0.25 0.5 0.85 ', step_power=0.0')"
$S --out $SO --tag a2 --set "$(an 0.25 0.5 0.85)"
$S --out $SO --tag a6 --set "$(an 0.25 0.5 0.85 ', step_power=0.5')"
$S --out $SO --tag a3 --set "$(an 1.0 0.5 0.85)"
$S --out $SO --tag a4 --set "$(an 0.25 0.3 0.75)"
$S --out $SO --tag a5 --set "$(an 0.25 0.5 0.85 ', step_power=0.0')" --set algorithm.beta_actor=5e-4
$S --out $SO --tag s1 --set algorithm.n_inf=4000
$S --out $SO --tag s2 --set algorithm.n_inf=4000 --set algorithm.n1=1.0
$S --out $SO --tag s3 "${BIG[@]}"
$S --out $SO --tag s4 --set algorithm.beta_actor=2e-3 --set algorithm.beta_critic=2e-3
python -m benchmarks.against_sac --report --out $SO
