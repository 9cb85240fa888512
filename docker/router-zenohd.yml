# The compose file's router (docker-compose.yml, AUCMDP_ROUTER=zenohd, the
# default): the stock zenoh router, pulled from Docker Hub. Its entrypoint
# runs zenohd with the service's command (-c FILE --listen ENDPOINT).
services:
  router:
    image: eclipse/zenoh:1.10.2
