#!/usr/bin/env bash
# Optional: the LeRobot venv (.venv-lerobot) behind `--policy lerobot` and `record --format lerobot`.
# lerobot 0.6.x needs Python >= 3.12 and torch < 2.12; the project venv (.venv) is Python 3.11 with
# torch 2.13, so lerobot gets its own interpreter. Installs lerobot (dataset, training, diffusion
# extras; versions pinned by requirements/lerobot/lock.txt) and the light server half of deva-bench
# from this checkout (no simulator stack). PyPI's torch for Linux x86_64 is a CUDA build: the venv is
# ~5.6 GB (docs/remote.md, LeRobot section). Safe to re-run: an up-to-date venv is left as it is.
#   PYTHON=/path/to/python3.12 scripts/setup_lerobot.sh     # default: python3.12 on PATH or pyenv's
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv-lerobot
REQS="requirements/lerobot/requirements.txt requirements/lerobot/lock.txt"
fail() { echo "[setup_lerobot] ERROR: $*" >&2; exit 2; }

is312() { "$1" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }
PY="${PYTHON:-}"
if [ -n "$PY" ]; then
  is312 "$PY" || fail "PYTHON=$PY is not a working Python >= 3.12 (lerobot 0.6 needs it)"
else
  for c in python3.12 python3.13 "$HOME"/.pyenv/versions/3.12*/bin/python /root/.pyenv/versions/3.12*/bin/python; do
    if is312 "$c"; then PY="$c"; break; fi
  done
  [ -n "$PY" ] || fail "no Python >= 3.12 found (lerobot 0.6 needs it): set PYTHON=/path/to/python3.12"
fi

stamp="$(cat $REQS pyproject.toml | sha256sum | cut -c1-16)"
check() { "$VENV/bin/python" -c 'import lerobot, torch, websockets, msgpack, deva_bench.policy.lerobot.server' 2>/dev/null; }
if [ -f "$VENV/.deva-stamp" ] && [ "$(cat "$VENV/.deva-stamp")" = "$stamp" ] && check; then
  echo "[setup_lerobot] $VENV is up to date ($("$VENV/bin/python" -c 'import lerobot, torch; print("lerobot", lerobot.__version__, "torch", torch.__version__)'))"
  exit 0
fi

[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV" || fail "cannot create $VENV with $PY"
pipi() {
  local rc=0
  set +e
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check "$@" 2>&1 | grep -v "is ignored: it is neither"
  rc=${PIPESTATUS[0]}
  set -e
  [ "$rc" -eq 0 ] || fail "pip install $* failed (exit $rc) in $VENV"
}
pipi -r requirements/lerobot/requirements.txt -c requirements/lerobot/lock.txt
# deva-bench itself, editable, without its declared dependencies (lerobot brings numpy, pyyaml,
# gymnasium, tqdm; requirements/lerobot/requirements.txt adds websockets and msgpack). pyproject says Python 3.11
# for the simulator stack; the server half runs on 3.12.
pipi --no-deps --ignore-requires-python -e .
check || fail "$VENV was built but 'import lerobot, torch, deva_bench.policy.lerobot.server' fails there (see pip's output above)"
echo "$stamp" > "$VENV/.deva-stamp"
echo "[setup_lerobot] done: $("$VENV/bin/python" -c 'import lerobot, torch; print("lerobot", lerobot.__version__, "torch", torch.__version__)'), $(du -sh "$VENV" | cut -f1) in $VENV"
