#!/usr/bin/env bash
# CTest entry for foxglove_test.js: `npm ci` from the committed lock file into
# INSTALL_DIR (the build tree, once), then the Node test.
#
#   run.sh INSTALL_DIR MODE [foxglove_test.js flags]
#
# Exits 77 (CTest's skip) when node or the npm packages are not available,
# except when the environment variable CI is set: there it fails.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
install_dir="$1"
shift

skip() {
  if [[ -n "${CI:-}" ]]; then
    echo "FAILED (CI is set): $*" >&2
    exit 1
  fi
  echo "SKIPPED: $*"
  exit 77
}

command -v node >/dev/null || skip "node not found (install Node.js with npm)"
command -v npm >/dev/null || skip "npm not found"
stamp="${install_dir}/node_modules/.package-lock.json"
if [[ ! -f "${stamp}" || "${here}/package-lock.json" -nt "${stamp}" ]]; then
  mkdir -p "${install_dir}"
  cp "${here}/package.json" "${here}/package-lock.json" "${install_dir}/"
  (cd "${install_dir}" && npm ci --no-audit --no-fund --loglevel=error) ||
    skip "npm ci failed in ${install_dir} (offline, or no registry access)"
fi
NODE_PATH="${install_dir}/node_modules" exec node "${here}/foxglove_test.js" "$@"
