#!/usr/bin/env bash
# Builds the image `metapolicy:local` (learner and worker) from the release binaries:
# makes the base image if it is missing, builds the binaries unless BINARIES names a
# directory that holds them, strips them into a small build context with the
# configs, and builds.
# Usage: deploy/build-images.sh
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
image=${IMAGE:-metapolicy:local}
"$here/base-image.sh"
binaries=${BINARIES:-}
if [ -z "$binaries" ]; then
  (cd "$here/.." && cargo build --release -q -p metapolicy-learner -p metapolicy-worker)
  binaries="$here/../target/release"
fi
context=$(mktemp -d)
trap 'rm -rf "$context"' EXIT
for b in learner worker; do
  strip -o "$context/$b" "$binaries/$b" 2> /dev/null || cp "$binaries/$b" "$context/$b"
done
cp "$here/Dockerfile" "$context/"
cp -r "$here/../configs" "$context/configs"
docker build -q -t "$image" --build-arg "BASE=${BASE_IMAGE:-metapolicy-base:bookworm}" "$context" > /dev/null
# Earlier builds of this image, now untagged.
docker image prune -f --filter label=org.metapolicy.image=learner-worker > /dev/null
echo "built $image"
