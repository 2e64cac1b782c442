#!/bin/sh
# Re-fetch the pinned three.js (package.json / package-lock.json) from the npm registry and vendor
# its minified module build and licence into the report package, checking the sha256 sums recorded
# in src/stressform/report/vendor/SHA256SUMS. `--record` writes new sums (after changing the pin).
set -eu
cd "$(dirname "$0")/.."
VENDOR=src/stressform/report/vendor
npm ci --ignore-scripts --no-audit --no-fund --silent
cp node_modules/three/build/three.module.min.js "$VENDOR/three.module.min.js"
cp node_modules/three/LICENSE "$VENDOR/THREE-LICENSE"
VERSION=$(node -p "require('./node_modules/three/package.json').version")
printf '%s\n' "$VERSION" > "$VENDOR/THREE-VERSION"
cd "$VENDOR"
if [ "${1:-}" = "--record" ]; then
  sha256sum three.module.min.js THREE-LICENSE > SHA256SUMS
  echo "recorded the sums of three $VERSION in $VENDOR/SHA256SUMS"
else
  sha256sum -c SHA256SUMS || { echo "error: $VENDOR: the fetched three $VERSION differs from SHA256SUMS (a changed pin: run scripts/vendor_three.sh --record)" >&2; exit 2; }
  echo "three $VERSION vendored in $VENDOR (sha256 checked)"
fi
