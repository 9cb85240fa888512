#!/usr/bin/env bash
# Submits a sharded sweep: an array of N shards, then the merge as a job
# that starts only when every shard succeeded.
#   examples/slurm/submit.sh SCENARIO.toml N SHARED_DIR
set -euo pipefail
SCENARIO=$1
N=$2
DIR=$3
HERE=$(cd "$(dirname "$0")" && pwd)
ARRAY=$(sbatch --parsable --array=0-$((N - 1)) "$HERE/shards.sbatch" "$SCENARIO" "$DIR/shards")
MERGE=$(sbatch --parsable --dependency=afterok:"$ARRAY" "$HERE/merge.sbatch" "$DIR/shards" "$DIR/results")
echo "shards: job $ARRAY (tasks 0-$((N - 1))), merge: job $MERGE; results in $DIR/results"
