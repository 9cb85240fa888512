#!/usr/bin/env bash
# Submits a sharded sweep: an array of N shards, then the merge as a job
# that starts only when every shard succeeded.
#   examples/slurm/submit.sh SCENARIO.toml N SHARED_DIR [SBATCH_OPTION...]
# Each SBATCH_OPTION (for example --cpus-per-task=8 --time=12:00:00) goes to
# the shards' array and overrides the #SBATCH line of shards.sbatch. For an
# option both jobs need, use Slurm's own input variables, which every sbatch
# reads: SBATCH_PARTITION, SBATCH_ACCOUNT, SBATCH_QOS.
# Prints the two job ids on its last line: "shards: job A ..., merge: job B".
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: $0 SCENARIO.toml N SHARED_DIR [SBATCH_OPTION...]" >&2
  exit 2
fi
SCENARIO=$1
N=$2
DIR=$3
shift 3
case $N in
  '' | *[!0-9]* | 0*) echo "$0: N: expected a positive count of shards, found '$N'" >&2; exit 2 ;;
esac
HERE=$(cd "$(dirname "$0")" && pwd)
ARRAY=$(sbatch --parsable --array=0-$((N - 1)) "$@" "$HERE/shards.sbatch" "$SCENARIO" "$DIR/shards")
MERGE=$(sbatch --parsable --dependency=afterok:"$ARRAY" "$HERE/merge.sbatch" "$DIR/shards" "$DIR/results")
echo "shards: job $ARRAY (tasks 0-$((N - 1))), merge: job $MERGE; results in $DIR/results"
