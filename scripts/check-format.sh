#!/usr/bin/env bash
# Fails when a tracked C++ file is not formatted as .clang-format says
# (Google style, 100 columns), and names each such file. Fix them with
#   git ls-files '*.cc' '*.h' | xargs clang-format -i
# Installs clang-format first when it is missing (scripts/setup.sh --format).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
"${ROOT}/scripts/setup.sh" --format

mapfile -t files < <(git ls-files '*.cc' '*.h')
bad=()
for f in "${files[@]}"; do
  if ! clang-format --dry-run --Werror "${f}" >/dev/null 2>&1; then bad+=("${f}"); fi
done
if [[ ${#bad[@]} -gt 0 ]]; then
  echo "check-format: ${#bad[@]} of ${#files[@]} files are not clang-format clean:" >&2
  printf '  %s\n' "${bad[@]}" >&2
  echo "fix: git ls-files '*.cc' '*.h' | xargs clang-format -i" >&2
  exit 1
fi
echo "check-format: all ${#files[@]} C++ files are clang-format clean ($(clang-format --version))"
