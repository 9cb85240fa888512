# The networked system as containers: a zenoh router, the auctioneer and a
# scalable agent service, all clients of the router (docs/network.md).
#
#   docker compose build
#   docker compose up --scale agent=10
#
# The agents start without a patient index: each asks the auctioneer for one
# through the registration query, so scale `agent` to exactly the run's
# `--patients` (10 here); extra agents are refused and exit. The
# allocations land in ./out/allocations.jsonl, one JSON line per step.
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
      - --run=demo
      - --scenario=/scenarios/demo.toml
      - --patients=10
      - --draw=0
      - --trial=0
      - --mechanism=regret-iterative
      - --log=/data/allocations.jsonl
      - --join-timeout=600
      - --connect=tcp/router:7447
      - --connect-timeout-ms=120000

  agent:
    image: aucmdp:latest
    depends_on:
      - router
      - auctioneer
    environment:
      RUST_LOG: warn
    command:
      - agent
      - --run=demo
      - --scenario=/scenarios/demo.toml
      - --patients=10
      - --draw=0
      - --trial=0
      - --join-timeout=600
      - --connect=tcp/router:7447
      - --connect-timeout-ms=120000
