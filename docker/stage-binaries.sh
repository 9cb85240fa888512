#!/bin/sh
# Stages this commit's release build for the image's BINARIES=staged path
# (Dockerfile): builds it (`cargo build --release --workspace --bins
# --locked`) and copies scenario, agent and auctioneer into docker/bin/,
# without their debug information (the release profile's line tables,
# three quarters of each file: `strip --strip-debug` keeps the symbols),
# with docker/bin/STAGED saying which commit they are (the image keeps it
# as /usr/local/share/aucmdp/BUILD). For a machine that cannot pull a Rust
# image; the binaries link against the host's glibc, so the host must run
# the base's Debian (bookworm) or an older one.
#
#   docker/stage-binaries.sh && AUCMDP_BINARIES=staged docker-compose build
set -eu
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
cargo build --release --workspace --bins --locked
for b in scenario agent auctioneer; do
    install -m 0755 "$target/release/$b" "docker/bin/$b"
    strip --strip-debug "docker/bin/$b"
done
commit=$(git rev-parse HEAD 2>/dev/null || echo unknown)
if [ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]; then
    commit="$commit+changes"
fi
echo "commit $commit, $(rustc --version), staged $(date -u +%Y-%m-%dT%H:%M:%SZ)" >docker/bin/STAGED
echo "stage-binaries: $(cat docker/bin/STAGED)"
