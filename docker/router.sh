#!/bin/sh
# The project's own zenoh router (`scenario router`, zenoh 1.10.2, the
# version of eclipse/zenoh:1.10.2) with zenohd's command line, so that the
# compose file's router service runs either image with the same command
# (AUCMDP_ROUTER=scenario in docker-compose.yml): `-c FILE` (zenohd's
# configuration flag) is `--zenoh-config FILE`; --listen and --connect are
# the same in both.
set -eu
if [ "${1:-}" = -c ] || [ "${1:-}" = --config ]; then
    config=$2
    shift 2
    set -- --zenoh-config "$config" "$@"
fi
exec scenario router "$@"
