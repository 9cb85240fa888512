# The image of the auctioneer, agent and gate services of the compose file
# (docker-compose.yml), of the project's own router (AUCMDP_ROUTER=scenario)
# and of `scenario` itself:
#
#   docker build -t aucmdp:latest .        # or: docker-compose build
#
# Two build arguments, both usable with the legacy builder (which builds
# every stage: no stage names an image but these two):
#
#   BASE      the runtime base, debian:bookworm-slim. Where nothing can be
#             pulled, docker/base-image.sh makes it locally under that name
#             from Debian's packages (debootstrap).
#   BINARIES  where the three binaries come from. A Rust image (the
#             default, rust:1.95-bookworm) compiles this source in the
#             build: `cargo build --release --locked --workspace --bins`,
#             its binaries kept without their debug information (the
#             release profile's line tables; strip --strip-debug).
#             `staged` takes the same release build, made on the host and
#             put in docker/bin/ by docker/stage-binaries.sh (no Rust image, no
#             compiler in the build; the host must be bookworm, or older
#             glibc, for the binaries to run on the base):
#
#               docker/stage-binaries.sh
#               docker build --build-arg BINARIES=staged -t aucmdp:latest .
#               AUCMDP_BINARIES=staged docker-compose build
#
# The image runs as a non-root user (10001); the compose services run as
# the deploying user, who owns the deployment's 0600 cards and credentials.
ARG BASE=debian:bookworm-slim
ARG BINARIES=rust:1.95-bookworm

# The host's release build, if docker/stage-binaries.sh staged one (the
# directory always exists: it holds its .gitignore).
FROM ${BASE} AS staged
COPY docker/bin/ /out/

# The binaries: from the stage above when BINARIES=staged, else compiled
# here in the Rust image BINARIES names.
FROM ${BINARIES} AS binaries
WORKDIR /src
COPY . .
RUN set -eu; \
    if [ -f /out/STAGED ]; then \
        echo "binaries staged on the host: $(cat /out/STAGED)"; \
    elif [ -d /out ]; then \
        echo "BINARIES=staged, but docker/bin/ holds no build: run docker/stage-binaries.sh first" >&2; \
        exit 1; \
    else \
        cargo build --release --locked --workspace --bins; \
        mkdir -p /out; \
        cp target/release/scenario target/release/agent target/release/auctioneer /out/; \
        strip --strip-debug /out/scenario /out/agent /out/auctioneer; \
        echo "compiled in the image build by $(rustc --version)" >/out/STAGED; \
    fi

FROM ${BASE}
RUN groupadd --gid 10001 aucmdp \
    && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /data \
        --shell /usr/sbin/nologin aucmdp \
    && mkdir -p /data && chown 10001:10001 /data
COPY --from=binaries /out/scenario /out/agent /out/auctioneer /usr/local/bin/
COPY --from=binaries /out/STAGED /usr/local/share/aucmdp/BUILD
# The project's router with zenohd's command line (docker-compose.yml).
# The arrival gates of the override `scenario deploy` writes run
# `scenario wait-step`.
COPY docker/router.sh /usr/local/bin/aucmdp-router
COPY scenarios /scenarios
# A process of the run never needs root: it reads its read-only files and
# talks to the router.
USER 10001:10001
WORKDIR /data
CMD ["scenario", "--help"]
