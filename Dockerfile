# The image of the auctioneer and agent services (docker-compose.yml), and of
# `scenario` itself. Build: docker compose build (or docker build -t aucmdp .).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --workspace --bins

FROM debian:bookworm-slim
COPY --from=build /src/target/release/scenario /src/target/release/agent /src/target/release/auctioneer /usr/local/bin/
COPY scenarios /scenarios
# A process of the run never needs root: it reads its read-only files and
# talks to the router. The compose override runs it as the deploying user,
# who owns the 0600 cards and credentials.
RUN mkdir -p /data && chown 10001:10001 /data
USER 10001:10001
WORKDIR /data
CMD ["scenario", "--help"]
