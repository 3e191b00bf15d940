#!/usr/bin/env bash
# `make run` (and the Docker image): a robot agent and a dashboard connected to it over a Unix
# socket. BACKEND=sim (default) or ros. The agent runs in its own process group and is ended
# with the dashboard.
set -euo pipefail
BIN=${BIN:-.venv/bin}
DATA_DIR=${DATA_DIR:-.data}
HOST=${HOST:-127.0.0.1}
PORT=${PORT:-8000}
ROBOT=${ROBOT:-duckiebot}
MAP=${MAP:-loop}
BACKEND=${BACKEND:-sim}
mkdir -p "$DATA_DIR"
# code-server from `make install-code-server`, for the IDE page
CODE_SERVER_BIN="$(cd "$(dirname "$0")/.." && pwd)/.tools/code-server/bin"
[ -d "$CODE_SERVER_BIN" ] && export PATH="$CODE_SERVER_BIN:$PATH"
SOCK="$DATA_DIR/agent.sock"
TOKEN="$DATA_DIR/agent.token"

setsid "$BIN/robot-agent" --backend "$BACKEND" --robot "$ROBOT" --map "$MAP" \
  --listen "unix:$SOCK" --token-file "$TOKEN" --log-level warning &
AGENT=$!
stop_agent() { kill -TERM -- "-$AGENT" 2>/dev/null || true; wait "$AGENT" 2>/dev/null || true; }
trap stop_agent EXIT INT TERM

for _ in $(seq 1 100); do [ -S "$SOCK" ] && break; sleep 0.1; done
[ -S "$SOCK" ] || { echo "the robot agent did not start" >&2; exit 1; }

"$BIN/dashboard" serve --data-dir "$DATA_DIR" --host "$HOST" --port "$PORT" \
  --robot "unix:$SOCK" --robot-token-file "$TOKEN"
