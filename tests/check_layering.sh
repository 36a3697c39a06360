#!/usr/bin/env bash
# Fails on an #include that runs against the dependency order (docs/architecture.md):
#   engine <- weights_io ; engine <- layers <- pro3d/models <- pro3d/api ; pro3d/models <- pro3d/tools <- pro3d/cli
# Each rule: folder, then the include prefixes it must not use.
set -euo pipefail
cd "${P3D_SOURCE_DIR:-$(dirname "$0")/..}"
rules=(
  "engine:layers/ weights_io/ pro3d/"
  "weights_io:layers/ pro3d/"
  "layers:pro3d/"
  "pro3d/models:pro3d/tools/ pro3d/cli/ pro3d/api/"
  "pro3d/api:pro3d/tools/ pro3d/cli/"
  "pro3d/tools:pro3d/cli/"
)
bad=0
for r in "${rules[@]}"; do
  dir=${r%%:*}
  for pre in ${r#*:}; do
    hits=$(grep -rsnE "^[[:space:]]*#[[:space:]]*include[[:space:]]+\"${pre}" "$dir" --include='*.h' --include='*.cpp' || true)
    if [ -n "$hits" ]; then
      echo "layering: $dir must not include $pre:"; echo "$hits"; bad=1
    fi
  done
done
# The public header includes only the standard library and its own version header.
if grep -nE '^#include "' pro3d/api/pro3d.h | grep -v '"pro3d/api/version.h"'; then
  echo "layering: pro3d/api/pro3d.h must include only <std> headers and pro3d/api/version.h"; bad=1
fi
[ $bad = 0 ] && echo "layering: ok"
# Self-check: the same rules must reject a tree with one wrong-way include.
if [ $bad = 0 ] && [ -z "${P3D_LAYERING_SELFTEST:-}" ]; then
  t=$(mktemp -d); trap 'rm -rf "$t"' EXIT
  mkdir -p "$t/engine" "$t/pro3d/api"; echo '#include "layers/conv.h"' > "$t/engine/x.h"; : > "$t/pro3d/api/pro3d.h"
  if P3D_LAYERING_SELFTEST=1 P3D_SOURCE_DIR="$t" bash "$0" >/dev/null; then
    echo "layering: self-check failed (a wrong-way include passed)"; exit 1
  fi
fi
exit $bad
