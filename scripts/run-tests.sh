#!/usr/bin/env bash
# Run pytest and read its exit status honestly: 0 passed, 5 means NOTHING was collected,
# which is neither a pass nor an ordinary failure: say so and fail, so that a broken test
# tree or an over-eager filter can never look green.
set -uo pipefail
python="$1"; shift
"$python" -m pytest "$@"
status=$?
case $status in
  0) echo "tests passed" ;;
  5) echo "error: pytest collected no tests (exit 5): the tests/ tree is missing or every test was filtered out" >&2
     exit 5 ;;
  *) echo "tests failed (pytest exit $status)" >&2 ;;
esac
exit $status
