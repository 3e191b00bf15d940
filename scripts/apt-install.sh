#!/usr/bin/env bash
# Install Debian packages (as root) without starting their services: installing docker.io must
# not start a Docker engine with default networking (a 172.17.x bridge and NAT rules); the tests
# start their own, loopback-only (scripts/dockerd-loopback).
set -euo pipefail
[ "$#" -gt 0 ] || exit 0
guard=""
if [ ! -e /usr/sbin/policy-rc.d ]; then
  printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod +x /usr/sbin/policy-rc.d && guard=1
fi
trap '[ -n "$guard" ] && rm -f /usr/sbin/policy-rc.d' EXIT
echo "installing Debian packages: $*"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@"
