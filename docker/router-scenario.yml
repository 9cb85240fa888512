# The compose file's router (docker-compose.yml) where nothing can be
# pulled, AUCMDP_ROUTER=scenario: the project's own router, `scenario
# router` (the same zenoh, 1.10.2) from the project's image, with zenohd's
# command line (docker/router.sh): the same command, the same mounted
# router.json5 with its users and access control.
services:
  router:
    image: aucmdp:latest
    entrypoint:
      - aucmdp-router
