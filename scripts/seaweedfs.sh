#!/usr/bin/env bash
# Build SeaweedFS (Apache-2.0; a real S3-compatible object store) from the Go module proxy into
# .cache/seaweedfs/weed, for the object store's tests and bench/cluster_load.py --s3 (tests/s3server.py
# uses it when it is there, moto's S3 server otherwise). About 5 minutes and 1 GB of Go modules on
# 2 cores, so scripts/setup.sh does not run it; run it once per machine.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=v0.0.0-20261109003541-7506e5f91cd6  # weed 4.53
OUT="$PWD/.cache/seaweedfs"
if [ -x "$OUT/weed" ] && [ "$(cat "$OUT/version" 2>/dev/null)" = "$VERSION" ]; then
  echo "seaweedfs: $OUT/weed is built"; exit 0
fi
command -v go >/dev/null || { echo "seaweedfs: needs Go (1.26 or newer)" >&2; exit 1; }
# its go.mod has replace directives, which `go install pkg@version` refuses: build it as the main module
SRC=$(go mod download -json "github.com/seaweedfs/seaweedfs@$VERSION" | python3 -c "import json,sys; print(json.load(sys.stdin)['Dir'])")
WORK=$(mktemp -d)
trap 'chmod -R u+w "$WORK"; rm -rf "$WORK"' EXIT
cp -r "$SRC/." "$WORK/"
chmod -R u+w "$WORK"
mkdir -p "$OUT"
echo "seaweedfs: building weed $VERSION (a few minutes)"
(cd "$WORK" && go build -o "$OUT/weed" ./weed)
echo "$VERSION" > "$OUT/version"
"$OUT/weed" version | head -1
