# Hosts apart: the ward on two networks, each with its own router, and the
# routers joined over TLS on a third, as two hospital sites would be. The
# first router, the auctioneer and the first patients are on ward-a; the
# second router, `router-b`, and the patients from FROM on are on ward-b;
# only the two routers are on the backbone. A patient on ward-b cannot
# reach the first router nor the auctioneer: its bids go through router-b,
# which joins the first router as one client that may do what its
# patients may, and lets through from the first router only what they may
# receive (docs/network.md, "Two routers"). Over a deployment made with
# --tls --second-router FROM:
#
#   target/release/scenario deploy scenarios/demo.toml --patients 10 \
#       --mechanism regret-iterative --draw 0 --trial 0 \
#       --tls --second-router 5 --out deploy
#   mkdir -p out
#   docker-compose -f docker-compose.yml -f docker-compose.hosts.yml \
#       -f deploy/compose.yml up -d
#
# The same variables as docker-compose.yml (AUCMDP_ROUTER chooses both
# routers' image).
services:
  router:
    networks:
      - ward-a
      - backbone

  auctioneer:
    networks:
      - ward-a

  router-b:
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
    depends_on:
      - router
    networks:
      - ward-b
      - backbone

networks:
  ward-a: {}
  ward-b: {}
  backbone: {}
