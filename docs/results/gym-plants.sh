#!/usr/bin/env bash
# docs/results.md, "Gymnasium plants against SAC" (issue 16): SB3's SAC (its defaults, gamma
# 0.99, on the env's raw observations) and IRAWC (gym-pendulum-irawc, and with the larger
# networks of the SAC issue's `big`) on gymnasium's Pendulum-v1 as the plant, 5 seeds, 100
# learning trials (200 steps each) and 20 greedy ones. Finished runs are read, not run again.
#   bash docs/results/gym-plants.sh   # SAC: about 7 min of a core a seed; IRAWC: 30 s a run
set -euo pipefail
cd "$(dirname "$0")/../.."
export IRL_PROGRESS=0
P=(--plant gym:Pendulum-v1 --seeds 1 2 3 4 5 --trials 100 --greedy 20 --threshold -1.0)
python -m benchmarks.against_sac "${P[@]}" --profiles gym-pendulum-irawc
python -m benchmarks.against_sac "${P[@]}" --no-sac --profiles gym-pendulum-irawc --tag big \
  --set algorithm.hidden_actor=40 --set algorithm.hidden_critic=80
python -m benchmarks.against_sac --plant gym:Pendulum-v1 --threshold -1.0 --report \
  --plot docs/results/against-sac-Pendulum-v1/pendulum.png
# InvertedDoublePendulum-v5 (MuJoCo): the same plant time for every learner (--steps) and the
# trial's return as the measure (its reward is ~9.3 a step however long the poles stand). SAC
# needs some 10^5 steps: about 35 minutes of a core a seed. The trial cap only keeps the
# budget of steps the stop rule (the default of 300 trials would end IRAWC's short trials first).
I=(--plant gym:InvertedDoublePendulum-v5 --measure return --threshold 9100 --steps 100000
   --trials 20000 --greedy 20 --seeds 1 2 3 4 5 --jobs 2)
python -m benchmarks.against_sac "${I[@]}" --profiles gym-idp-irawc
python -m benchmarks.against_sac "${I[@]}" --no-sac --profiles gym-idp-irawc --tag big \
  --set algorithm.hidden_actor=40 --set algorithm.hidden_critic=80
python -m benchmarks.against_sac "${I[@]}" --report \
  --plot docs/results/against-sac-InvertedDoublePendulum-v5/idp.png
# The screen on seed 1: one change at a time, none learned (docs/results.md).
SC=(--plant gym:InvertedDoublePendulum-v5 --measure return --threshold 9100 --steps 100000
    --trials 20000 --greedy 20 --seeds 1 --jobs 1 --no-sac --profiles gym-idp-irawc
    --out docs/results/against-sac-InvertedDoublePendulum-v5/screen)
python -m benchmarks.against_sac "${SC[@]}" --tag v005 --set distribution.variance=0.05
python -m benchmarks.against_sac "${SC[@]}" --tag v1 --set distribution.variance=1.0
python -m benchmarks.against_sac "${SC[@]}" --tag g099 --set algorithm.gamma=0.99
python -m benchmarks.against_sac "${SC[@]}" --tag v005-g099 --set distribution.variance=0.05 \
  --set algorithm.gamma=0.99
python -m benchmarks.against_sac "${SC[@]}" --report
