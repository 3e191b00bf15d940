#!/usr/bin/env bash
# Build the robot image against a locally made Debian base (no image registry is reachable
# here) with a loopback-only Docker engine, start it, and check /healthz. Prints timings.
# Needs root, docker.io and debootstrap (apt-get install -y docker.io debootstrap), and `make vendor`.
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d /tmp/rd-docker-XXXX)
port=${PORT:-18765}
export DOCKER_HOST
DOCKER_HOST=$(scripts/dockerd-loopback "$work/engine")
cleanup() {
  docker rm -f rd-image-check >/dev/null 2>&1 || true
  if [ -f "$work/engine/dockerd.pid" ]; then
    pid=$(cat "$work/engine/dockerd.pid"); kill "$pid" 2>/dev/null || true
    for _ in $(seq 1 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  fi
  umount "$work/engine/exec/netns/default" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
t0=$(date +%s)
if ! docker image inspect local/bookworm >/dev/null 2>&1; then
  debootstrap --variant=minbase bookworm "$work/rootfs" >"$work/debootstrap.log" 2>&1
  # This machine reaches the registries through a TLS-inspecting egress: the local base trusts
  # the same extra CAs as the host (they are installed when the image installs ca-certificates).
  mkdir -p "$work/rootfs/usr/local/share/ca-certificates"
  cp /usr/local/share/ca-certificates/*.crt "$work/rootfs/usr/local/share/ca-certificates/" 2>/dev/null || true
  tar -C "$work/rootfs" -c . | docker import \
    --change "ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt" - local/bookworm >/dev/null
fi
t1=$(date +%s)
docker build --network host --build-arg BASE=local/bookworm --build-arg ROS_FROM=pip \
  -t robot-dashboard:check . >"$work/build.log" 2>&1 || { tail -40 "$work/build.log"; exit 1; }
t2=$(date +%s)
docker run -d --name rd-image-check --network host -e PORT="$port" -e BACKEND=sim robot-dashboard:check >/dev/null
ok=""
for _ in $(seq 1 60); do
  if curl -fsS "http://127.0.0.1:$port/healthz" >"$work/health.json" 2>/dev/null; then ok=1; break; fi
  sleep 1
done
t3=$(date +%s)
docker logs rd-image-check 2>&1 | tail -5
[ -n "$ok" ] || { echo "the container did not answer /healthz"; exit 1; }
echo "healthz: $(cat "$work/health.json")"
echo "user: $(docker exec rd-image-check id -un)"
# the Duckietown types, built into the image: importable and serialisable (no DDS participant)
docker exec rd-image-check /opt/venv/bin/python -c "
from rclpy.serialization import serialize_message
from duckietown_msgs.msg import BoolStamped, LEDPattern, Twist2DStamped, WheelEncoderStamped, WheelsCmdStamped
print('duckietown_msgs:', len(serialize_message(Twist2DStamped(v=0.1, omega=0.2))), 'bytes per Twist2DStamped')
" || { echo "duckietown_msgs is not importable in the image"; exit 1; }
echo "base image: $((t1 - t0)) s, build: $((t2 - t1)) s, start to healthy: $((t3 - t2)) s"
echo "image size: $(docker image inspect robot-dashboard:check --format '{{.Size}}') bytes"
