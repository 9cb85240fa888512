# The networked system as containers: a zenoh router, the auctioneer and
# one agent service per patient, all clients of the router
# (docs/network.md). The patient services come from the override that
# `scenario deploy` writes, since each patient's card is its own:
#
#   cargo run --release -p scenario -- deploy scenarios/demo.toml \
#       --patients 10 --mechanism regret-iterative --draw 0 --trial 0 --out deploy
#   docker compose build
#   docker compose -f docker-compose.yml -f deploy/compose.yml up
#
# The override mounts the ward file (public facts only) into the auctioneer
# at /ward/ward.json and each patient's card into that patient's service
# alone, read-only. The allocations land in ./out/allocations.jsonl, one
# JSON line per step.
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  auctioneer:
    build: .
    image: aucmdp:latest
    depends_on:
      - router
    volumes:
      - ./out:/data
    command:
      - auctioneer
      - --ward=/ward/ward.json
      - --log=/data/allocations.jsonl
      - --join-timeout=600
      - --connect=tcp/router:7447
      - --connect-timeout-ms=120000
