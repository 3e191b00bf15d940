#!/usr/bin/env bash
# `make run` (and the Docker image): a robot agent and a dashboard connected to it over a Unix
# socket. BACKEND=sim (default) or ros. ROBOTS=N (sim) starts a lab of N robots in one world,
# named ROBOT, ROBOT2, ..., ROBOTN, one socket each, all linked to the dashboard. The dashboard
# runs on its production server (gunicorn); DEV=1 runs Werkzeug's development server instead.
# The agent runs in its own process group. SIGTERM or Ctrl-C (docker stop) goes to the dashboard
# first, which stops the robots and exits, then the agent is ended.
set -euo pipefail
BIN=${BIN:-.venv/bin}
DATA_DIR=${DATA_DIR:-.data}
HOST=${HOST:-127.0.0.1}
PORT=${PORT:-8000}
ROBOT=${ROBOT:-duckiebot}
MAP=${MAP:-loop}
BACKEND=${BACKEND:-sim}
ROBOTS=${ROBOTS:-1}
mkdir -p "$DATA_DIR"
# code-server from `make install-code-server`, for the IDE page
CODE_SERVER_BIN="$(cd "$(dirname "$0")/.." && pwd)/.tools/code-server/bin"
[ -d "$CODE_SERVER_BIN" ] && export PATH="$CODE_SERVER_BIN:$PATH"
TOKEN="$DATA_DIR/agent.token"  # one token for all robots: the dashboard has one robot token

if [ "$ROBOTS" = 1 ]; then
  SOCKS=("$DATA_DIR/agent.sock")
  setsid "$BIN/robot-agent" --backend "$BACKEND" --robot "$ROBOT" --map "$MAP" \
    --listen "unix:${SOCKS[0]}" --token-file "$TOKEN" --log-level warning &
else
  [[ "$ROBOTS" =~ ^[0-9]+$ ]] || { echo "ROBOTS must be a number of robots, not '$ROBOTS'" >&2; exit 2; }
  SOCKS=("$DATA_DIR/$ROBOT.sock")
  for n in $(seq 2 "$ROBOTS"); do SOCKS+=("$DATA_DIR/$ROBOT$n.sock"); done
  setsid "$BIN/robot-agent" --backend "$BACKEND" --robot "$ROBOT" --map "$MAP" --lab "$ROBOTS" \
    --listen "unix:$DATA_DIR/{robot}.sock" --token-file "$TOKEN" --log-level warning &
fi
AGENT=$!
stop_agent() { kill -TERM -- "-$AGENT" 2>/dev/null || true; wait "$AGENT" 2>/dev/null || true; }
trap stop_agent EXIT INT TERM

for sock in "${SOCKS[@]}"; do
  for _ in $(seq 1 100); do [ -S "$sock" ] && break; kill -0 "$AGENT" 2>/dev/null || break; sleep 0.1; done
  [ -S "$sock" ] || { echo "the robot agent did not start ($sock)" >&2; exit 1; }
done
ADDRESSES=$(printf 'unix:%s,' "${SOCKS[@]}")

"$BIN/dashboard" serve --data-dir "$DATA_DIR" --host "$HOST" --port "$PORT" \
  --robot "${ADDRESSES%,}" --robot-token-file "$TOKEN" ${DEV:+--dev} &
DASHBOARD=$!
stop_all() { kill -TERM "$DASHBOARD" 2>/dev/null || true; wait "$DASHBOARD" 2>/dev/null || true; stop_agent; }
trap stop_all INT TERM
wait "$DASHBOARD"
