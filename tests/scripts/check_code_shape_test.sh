#!/usr/bin/env bash
# scripts/check_code_shape.py on made-up sources: a function of 81 lines is reported (and 80 is not) however
# its body is dressed (comments, strings with braces, lambdas, a constructor's initialiser list, a class
# scope); aggregate initialisers and namespaces are not functions.
set -uo pipefail
cd "$(dirname "$0")/../.."
dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT
fail=0
body() {  # body N: N - 2 lines, so that the braces make the function N lines long
  for ((i = 0; i < $1 - 2; ++i)); do echo "  x += \"}{\"[0]; // } {"; done
}
{
  echo 'namespace a { namespace {'
  echo 'const int kTable[] = {'; for ((i = 0; i < 90; ++i)); do echo "  $i,"; done; echo '};'
  echo 'int Short() {'; body 80; echo '}'
  echo 'int Long(int x) {'; body 81; echo '}'
  echo '} }'
  echo 'struct S {'
  echo '  S(int v) : v_{v}, w_(v) {'; body 81; echo '  }'
  echo '  int v_, w_;'
  echo '  auto Lambdas() const -> int {'; echo '    auto f = [&] {'; body 79; echo '    };'; echo '  }'
  echo '};'
  echo '/* int Commented() {'; body 90; echo '} */'
} > "$dir/shape.cc"
out=$(python3 scripts/check_code_shape.py "$dir/shape.cc" 2>/dev/null); code=$?
expect() {  # expect "what" condition
  if ! eval "$2"; then echo "FAIL: $1"; echo "$out"; fail=1; fi
}
expect "exit code 1 with offenders" '[ "$code" = 1 ]'
expect "Long reported" '[[ "$out" == *"Long: 81 lines"* ]]'
expect "the constructor reported" '[[ "$out" == *"S: 81 lines"* ]]'
expect "the function holding a lambda reported" '[[ "$out" == *"Lambdas: 81 lines"* ]]'
expect "Short not reported" '[[ "$out" != *"Short"* ]]'
expect "the table and the comment not reported" '[[ "$out" != *"kTable"* && "$out" != *"Commented"* ]]'
expect "three offenders" '[ "$(echo "$out" | wc -l)" = 3 ]'
printf 'int F() {\n  return 1;\n}\n' > "$dir/ok.cc"
python3 scripts/check_code_shape.py "$dir/ok.cc" > /dev/null || { echo "FAIL: a short file is reported"; fail=1; }
long_file=$(python3 scripts/check_code_shape.py --max-file-lines 2 "$dir/ok.cc" 2>&1)
[[ "$long_file" == *"file of 3 lines"* ]] || { echo "FAIL: a long file is not reported: $long_file"; fail=1; }
[ "$fail" = 0 ] && echo "check_code_shape_test: ok"
exit "$fail"
