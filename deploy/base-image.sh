#!/usr/bin/env bash
# Makes the base image the Dockerfile starts from, on a machine with a Docker engine
# but no image registry: debootstraps a minimal Debian (the host's release) from the
# host's own Debian mirror and `docker import`s it. With a registry you do not need
# this: build the Dockerfile with `--build-arg BASE=debian:bookworm-slim`.
#
# Usage: deploy/base-image.sh            (does nothing when the image exists)
# Env:   BASE_IMAGE (default metapolicy-base:bookworm), MIRROR (default: the first
#        Debian mirror in the host's apt sources), SUITE (default: the host's).
set -euo pipefail

image=${BASE_IMAGE:-metapolicy-base:bookworm}
if docker image inspect "$image" > /dev/null 2>&1; then
  echo "base image $image is there already"
  exit 0
fi

suite=${SUITE:-$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")}
mirror=${MIRROR:-}
if [ -z "$mirror" ]; then
  # deb822 sources first, then one-line sources.
  mirror=$(awk '/^URIs:/ && $2 !~ /security/ {print $2; exit}' /etc/apt/sources.list.d/*.sources 2> /dev/null || true)
fi
if [ -z "$mirror" ]; then
  mirror=$(awk '$1 == "deb" && $0 !~ /security/ {for (i = 2; i <= NF; i++) if ($i ~ /^https?:/) {print $i; exit}}' \
    /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2> /dev/null || true)
fi
if [ -z "$mirror" ]; then
  echo "no Debian mirror found in the apt sources: set MIRROR" >&2
  exit 1
fi

if ! command -v debootstrap > /dev/null; then
  echo "installing debootstrap"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap > /dev/null
fi

root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
echo "debootstrapping $suite (minbase) into $root"
debootstrap --variant=minbase "$suite" "$root" "$mirror" > "$root.log" 2>&1 || {
  tail -20 "$root.log" >&2
  exit 1
}
rm -f "$root.log"
# What an image does not need.
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* "$root"/usr/share/doc/* \
  "$root"/usr/share/man/* "$root"/usr/share/locale/*
tar --numeric-owner -C "$root" -c . | docker import - "$image" > /dev/null
echo "imported $image ($(docker image inspect --format '{{.Size}}' "$image") bytes)"
