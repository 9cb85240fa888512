#!/usr/bin/env bash
# One shard of a sweep per task of the array: K and N come from Slurm
# (SLURM_ARRAY_TASK_ID less SLURM_ARRAY_TASK_MIN, SLURM_ARRAY_TASK_COUNT).
# Submit with submit.sh, or by hand:
#   sbatch --array=0-31 shards.sbatch scenarios/setup-a.toml /shared/shards
#SBATCH --job-name=aucmdp-shard
#SBATCH --cpus-per-task=4
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=aucmdp-shard-%A_%a.log
set -euo pipefail
SCENARIO=$1
SHARDS=$2
SCENARIO_BIN=${SCENARIO_BIN:-scenario}
exec "$SCENARIO_BIN" run "$SCENARIO" --shard slurm --out "$SHARDS" \
  --threads "${SLURM_CPUS_PER_TASK:-1}"
