# The networked system as containers: a zenoh router enforcing the run's
# access control, the auctioneer and one agent service per patient, every
# one of them authenticated with its own credentials (docs/network.md,
# "Threat model"). What is the run's own comes from the override that
# `scenario deploy` writes: the router's configuration and users, the
# auctioneer's ward and credentials, and one service per patient with its
# own card and credentials:
#
#   cargo run --release -p scenario -- deploy scenarios/demo.toml \
#       --patients 10 --mechanism regret-iterative --draw 0 --trial 0 --out deploy
#   mkdir -p out
#   docker compose build
#   docker compose -f docker-compose.yml -f deploy/compose.yml up
#
# Every file is mounted read-only. The allocations land in
# ./out/allocations.jsonl, one JSON line per step: the auctioneer's
# write-ahead log, on a volume, from which a restarted auctioneer resumes
# the run. Agents keep nothing: a restarted agent rejoins from its card and
# the auctioneer's log. Every service restarts on failure, so a crash costs
# the steps it lasts, not the run:
#
#   docker compose -f docker-compose.yml -f deploy/compose.yml restart auctioneer
#   docker compose -f docker-compose.yml -f deploy/compose.yml restart patient-3
#   docker compose -f docker-compose.yml -f deploy/compose.yml restart router   # within the grace period (30 s)
#
# The router's port is published on this host's loopback only: publish it
# on another interface (and deploy with --tls) for agents on other hosts.
services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command:
      - -c
      - /etc/zenoh/router.json5
    ports:
      - "127.0.0.1:7447:7447"

  auctioneer:
    build: .
    image: aucmdp:latest
    # A bounded number of tries: an auctioneer refused its log (another
    # run's, or a finished run's) exits 2 every time.
    restart: on-failure:5
    depends_on:
      - router
    volumes:
      - ./out:/data
    command:
      - auctioneer
      - --ward=/ward/ward.json
      - --zenoh-config=/zenoh/auctioneer.json5
      - --log=/data/allocations.jsonl
      - --join-timeout=600
      - --connect=tcp/router:7447
      - --connect-timeout-ms=120000
