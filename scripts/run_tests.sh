#!/usr/bin/env bash
# colcon test for every package, then the system tests under test/, with pytest's summary lines.
# Exits non-zero when any test fails (colcon test alone exits 0 on failures).
set -uo pipefail
cd "$(dirname "$0")/.."
set +u; source "${SCANBOT_VENV:-.venv}/bin/activate"; source install/setup.bash; set -u
mkdir -p log
rc=0
# the build skips the workspace's tf2_msgs where a ROS install has one (scripts/colcon_build.sh):
# then there is nothing of it to test
skip=()
[ -d build/tf2_msgs ] || skip=(--packages-skip tf2_msgs)
colcon --log-base log test "${skip[@]}" --return-code-on-test-failure \
  --pytest-args -q -p no:cacheprovider "$@" \
  --event-handlers console_direct- console_cohesion+ summary+ > log/colcon_test.txt 2>&1 || rc=$?
# per package: its name and pytest's summary line
awk '/^--- output: /{pkg=$3} /^(=+ )?[0-9]+ (passed|failed|error)|^FAILED |^ERROR /{print "  " pkg ": " $0}' log/colcon_test.txt
if [ $rc -ne 0 ]; then
  echo "---- colcon test failed (rc=$rc); full log: log/colcon_test.txt; the failing packages:"
  colcon --log-base log test-result --verbose | tail -60
fi
echo "---- system tests (test/)"
python -m pytest -q -p no:cacheprovider test "$@" > log/system_test.txt 2>&1; src=$?
grep -E '^(=+ )?[0-9]+ (passed|failed|error)|^FAILED |^ERROR ' log/system_test.txt | sed 's/^/  system: /'
[ "$src" -eq 0 ] || { rc=1; tail -80 log/system_test.txt; }
colcon --log-base log test-result --all > log/test_result.txt 2>&1 || true
echo "---- $(tail -1 log/test_result.txt)"
[ $rc -eq 0 ] && echo "ALL TESTS PASSED" || echo "TESTS FAILED"
exit $rc
