#!/bin/sh
# Makes the image's base (the Dockerfile's BASE, debian:bookworm-slim by
# default) on a machine that cannot pull it: a minimal Debian bookworm
# from Debian's own packages (debootstrap --variant=minbase), imported
# into the local engine under the base's name, so that `docker build` and
# `docker-compose build` run unchanged. Where the base can be pulled there
# is nothing to do: do not run this.
#
#   docker/base-image.sh [IMAGE]      # IMAGE: debian:bookworm-slim by default
#
# It does nothing when IMAGE is already in the engine (FORCE=1 makes it
# again). Needs root and debootstrap (apt-get install debootstrap); the
# packages come from DEBIAN_MIRROR, by default the Debian archive this
# machine's own apt uses (its first `deb` source that is not a security
# archive). About a minute and 80 MB.
set -eu

image=${1:-${AUCMDP_BASE:-debian:bookworm-slim}}
suite=${DEBIAN_SUITE:-bookworm}
# The archive this machine's apt installs from: deb822 sources first, then
# the one-line format.
host_mirror() {
    for f in /etc/apt/sources.list.d/*.sources; do
        [ -f "$f" ] || continue
        awk '/^URIs:/ { for (i = 2; i <= NF; i++) if ($i !~ /-security\/?$/) { print $i; exit } }' "$f"
    done
    if [ -f /etc/apt/sources.list ]; then
        awk '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i ~ /^[a-z+]+:\/\//) { if ($i !~ /-security\/?$/) print $i; break } }' /etc/apt/sources.list
    fi
}
mirror=${DEBIAN_MIRROR:-$(host_mirror | head -n 1)}
if [ -z "$mirror" ]; then
    echo "base-image: no Debian archive in this machine's apt sources: set DEBIAN_MIRROR to one" >&2
    exit 2
fi

if [ "${FORCE:-0}" != 1 ] && docker image inspect "$image" >/dev/null 2>&1; then
    echo "base-image: $image is already in the engine (FORCE=1 to make it again)"
    exit 0
fi
if ! command -v debootstrap >/dev/null 2>&1; then
    echo "base-image: debootstrap is not installed: apt-get install debootstrap" >&2
    exit 2
fi
if [ "$(id -u)" != 0 ]; then
    echo "base-image: debootstrap needs root" >&2
    exit 2
fi

root=$(mktemp -d /tmp/aucmdp-base.XXXXXX)
trap 'rm -rf "$root"' EXIT INT TERM
echo "base-image: debootstrap --variant=minbase $suite from $mirror"
debootstrap --variant=minbase "$suite" "$root" "$mirror" >"$root.log" 2>&1 || {
    tail -n 30 "$root.log" >&2
    echo "base-image: debootstrap failed (whole log: $root.log)" >&2
    exit 1
}
rm -f "$root.log"

# Slim, as debian:*-slim: no package lists or caches, no documentation
# but the copyright notices, no manual pages, no translations, no logs of
# the install; and dpkg told to leave them out of later installs too.
cat >"$root"/etc/dpkg/dpkg.cfg.d/docker-slim <<'END'
path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/man/*
path-exclude /usr/share/info/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
path-exclude /usr/share/lintian/*
END
find "$root"/usr/share/locale -mindepth 1 -maxdepth 1 -not -name locale.alias -exec rm -rf {} +
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* \
    "$root"/var/cache/debconf/*-old "$root"/var/lib/dpkg/*-old \
    "$root"/usr/share/man/* "$root"/usr/share/info/* \
    "$root"/usr/share/lintian "$root"/usr/share/linda \
    "$root"/var/log/* "$root"/tmp/* "$root"/var/tmp/*
find "$root"/usr/share/doc -mindepth 1 -not -name copyright -not -type d -delete
find "$root"/usr/share/doc -mindepth 1 -type d -empty -delete
# The sources debian images carry, so that apt-get update works in a
# derived image wherever the mirror is reachable.
rm -f "$root"/etc/apt/sources.list
cat >"$root"/etc/apt/sources.list.d/debian.sources <<EOF
Types: deb
URIs: $mirror
Suites: $suite $suite-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: ${mirror%/}-security
Suites: $suite-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
# No host's identity in the image.
: >"$root"/etc/hostname
rm -f "$root"/etc/machine-id "$root"/var/lib/dbus/machine-id
: >"$root"/etc/resolv.conf

tar --numeric-owner --xattrs -C "$root" -c . | docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["bash"]' \
    --message "debootstrap --variant=minbase $suite ($mirror), docker/base-image.sh" \
    - "$image" >/dev/null
echo "base-image: made $image ($(docker image inspect -f '{{.Size}}' "$image" | awk '{printf "%.0f MB", $1 / 1e6}'))"
