#!/usr/bin/env bash
# check_format.sh - fails, naming the files, when a C or C++ source differs
# from what clang-format makes of it under .clang-format (fix: clang-format -i).
set -euo pipefail
cd "$(dirname "$0")/.."
mapfile -t files < <(git ls-files '*.c' '*.h' '*.cc' 2> /dev/null || find . -name '*.[ch]' -o -name '*.cc')
bad=()
for f in "${files[@]}"; do
  clang-format --dry-run --Werror "$f" > /dev/null 2>&1 || bad+=("$f")
done
if [ ${#bad[@]} -gt 0 ]; then
  echo "check_format: not formatted (clang-format -i FILE): ${bad[*]}" >&2
  exit 1
fi
echo "check_format: ${#files[@]} files formatted"
