#!/usr/bin/env bash
# The merge, after every task of the array succeeded
# (--dependency=afterok:<array job>; submit.sh sets it).
#SBATCH --job-name=aucmdp-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=00:30:00
#SBATCH --output=aucmdp-merge-%j.log
set -euo pipefail
SHARDS=$1
RESULTS=$2
SCENARIO_BIN=${SCENARIO_BIN:-scenario}
mkdir -p "$RESULTS"
"$SCENARIO_BIN" merge "$SHARDS" --json --out "$RESULTS" > "$RESULTS/results.json"
"$SCENARIO_BIN" merge "$SHARDS" --plot "$RESULTS/rewards.png" \
  --plot-paired "$RESULTS/paired.png" > "$RESULTS/table.txt"
