# The networked system as containers: a zenoh router enforcing the run's
# access control, the auctioneer and one agent service per patient, every
# one of them authenticated with its own credentials (docs/network.md,
# "Threat model"). What is the run's own comes from the override that
# `scenario deploy` writes: the router's configuration and users, the
# auctioneer's ward and credentials, one service per patient with its own
# card and credentials, and for patients arriving later an arrival gate:
#
#   target/release/scenario deploy scenarios/demo.toml \
#       --patients 10 --mechanism regret-iterative --draw 0 --trial 0 --out deploy
#   mkdir -p out
#   docker-compose build            # or docker compose build
#   docker-compose -f docker-compose.yml -f deploy/compose.yml up -d
#   docker wait "$(docker-compose -f docker-compose.yml -f deploy/compose.yml ps -q auctioneer)"
#   target/release/scenario replay out/allocations.jsonl --deploy deploy --json
#   docker-compose -f docker-compose.yml -f deploy/compose.yml down
#
# Variables (all optional):
#   AUCMDP_ROUTER    zenohd (default): the stock eclipse/zenoh:1.10.2 image;
#                    scenario: the project's own router (`scenario router`,
#                    the same zenoh) from the project's image, for a machine
#                    that cannot pull (docker/router-*.yml)
#   AUCMDP_OUT       the auctioneer's directory on the host (./out): give
#                    each run a new one, created by the deploying user
#   AUCMDP_BASE      the image's base (debian:bookworm-slim; without a
#                    registry, docker/base-image.sh makes it)
#   AUCMDP_BINARIES  the image's binaries: a Rust image to compile them in
#                    (rust:1.95-bookworm), or staged (docker/stage-binaries.sh)
#
# Every file is mounted read-only, every root file system is read-only,
# every service drops all capabilities and cannot gain privileges. The
# allocations land in $AUCMDP_OUT/allocations.jsonl, one JSON line per
# step: the auctioneer's write-ahead log, from which a restarted
# auctioneer resumes the run. Agents keep nothing: a restarted agent
# rejoins from its card and the auctioneer's log. Every service restarts
# on failure, so a crash costs the steps it lasts, not the run:
#
#   docker-compose -f docker-compose.yml -f deploy/compose.yml restart auctioneer
#   docker-compose -f docker-compose.yml -f deploy/compose.yml restart patient-3
#   docker-compose -f docker-compose.yml -f deploy/compose.yml restart router   # within the grace period (30 s)
#
# The router's port is published on this host's loopback only: publish it
# on another interface (and deploy with --tls) for agents on other hosts.
services:
  router:
    extends:
      file: docker/router-${AUCMDP_ROUTER:-zenohd}.yml
      service: router
    restart: unless-stopped
    init: true
    read_only: true
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    command:
      - -c
      - /etc/zenoh/router.json5
    ports:
      - "127.0.0.1:7447:7447"

  auctioneer:
    build:
      context: .
      args:
        BASE: ${AUCMDP_BASE:-debian:bookworm-slim}
        BINARIES: ${AUCMDP_BINARIES:-rust:1.95-bookworm}
    image: aucmdp:latest
    # A bounded number of tries: an auctioneer refused its log (another
    # run's, or a finished run's) exits 2 every time.
    restart: on-failure:5
    init: true
    read_only: true
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    depends_on:
      - router
    environment:
      RUST_LOG: ${RUST_LOG:-warn}
    volumes:
      - ${AUCMDP_OUT:-./out}:/data
    command:
      - auctioneer
      - --ward=/ward/ward.json
      - --zenoh-config=/zenoh/auctioneer.json5
      - --log=/data/allocations.jsonl
      - --join-timeout=600
      - --connect=tcp/router:7447
      - --connect-timeout-ms=120000
