# Sourced by the long-run scripts: the workspace environment, and optionally a frozen copy of a
# commit's packages (SNAPSHOT=DIR from scripts/snapshot.sh), imported first, its commit recorded.
set +u; source .venv/bin/activate; source install/setup.bash; set -u
if [ -n "${SNAPSHOT:-}" ]; then
  export PYTHONPATH="$SNAPSHOT:$PYTHONPATH"
  [ -f "$SNAPSHOT/COMMIT" ] && export SCANBOT_CODE_VERSION="$(cat "$SNAPSHOT/COMMIT")"
fi
