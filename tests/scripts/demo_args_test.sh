#!/usr/bin/env bash
# scripts/demo.sh's arguments: every bad combination is refused with exit code 2 and a line saying why,
# before anything is installed, built or trained.
set -uo pipefail
cd "$(dirname "$0")/../.."
fail=0
expect_refused() {  # expect_refused "message part" args...
  local want=$1; shift
  local err code
  err=$(scripts/demo.sh "$@" 2>&1 >/dev/null); code=$?
  if [ "$code" != 2 ] || [[ "$err" != *"$want"* ]]; then
    echo "FAIL: demo.sh $* -> exit $code, stderr: $err (wanted exit 2 and '$want')"; fail=1
  else
    echo "ok: demo.sh $* refused: ${err%%$'\n'*}"
  fi
}
expect_refused "--more needs whole minutes" --more
expect_refused "--more needs whole minutes" --more 0
expect_refused "--more needs whole minutes" --more ten
expect_refused "one or the other" --more 5 --retrain
expect_refused "two demos" --real --kitti
expect_refused "usage:" --frobnicate
exit $fail
