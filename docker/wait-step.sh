#!/bin/sh
# An arrival gate of the compose deployment: exits once the auctioneer's
# log LOG holds STEPS steps (allocation records), the moment `scenario
# launch` starts the process of a patient arriving at step STEPS + 1, so
# that a later patient's container starts, and registers, in the middle of
# the run as a patient walking in would.
#
#   aucmdp-wait-step LOG STEPS
#
# A run that ends (its finish record) before that step never needs the
# patient: the gate fails, saying so, rather than hold `up` forever.
set -eu
log=$1
steps=$2
while :; do
    logged=$(grep -c '^{"event":"allocation"' "$log" 2>/dev/null || true)
    if [ "${logged:-0}" -ge "$steps" ]; then
        echo "the log holds $logged steps (waited for $steps)"
        exit 0
    fi
    if grep -q '^{"event":"finish"' "$log" 2>/dev/null; then
        echo "the run finished after $logged steps, before step $steps: this patient never arrives" >&2
        exit 1
    fi
    sleep 0.2
done
