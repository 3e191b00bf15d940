#!/usr/bin/env bash
# Install code-server from the npm registry only (no GitHub downloads), into PREFIX.
# usage: scripts/install-code-server.sh PREFIX [VERSION]
# 4.100.3 is the last release that runs on Node 20. Needs (Debian): build-essential pkg-config
# libkrb5-dev libx11-dev libxkbfile-dev libsecret-1-dev ripgrep.
set -euo pipefail
PREFIX=$(realpath -m "${1:?usage: install-code-server.sh PREFIX [VERSION]}")
VERSION=${2:-4.100.3}
NODEDIR=$(dirname "$(dirname "$(readlink -f "$(command -v node)")")")
export npm_config_nodedir=$NODEDIR npm_config_yes=true   # node headers from the local node, not downloaded
echo "installing code-server $VERSION into $PREFIX (node $(node --version))"
# The package's own postinstall runs a nested npm install that breaks in a global install;
# do its steps by hand instead.
npm install -g --prefix "$PREFIX" "code-server@$VERSION" --ignore-scripts --no-audit --no-fund --loglevel=error
CS="$PREFIX/lib/node_modules/code-server"
(cd "$CS" && npm rebuild argon2 --loglevel=error)
cd "$CS/lib/vscode"
npm install --omit=dev --ignore-scripts --no-audit --no-fund --loglevel=error
mkdir -p node_modules/@vscode/ripgrep/bin
ln -sf "$(command -v rg)" node_modules/@vscode/ripgrep/bin/rg   # instead of a download from GitHub
npm rebuild --loglevel=error                                     # native modules: node-pty, spdlog, ...
(cd bin/remote-cli && ln -sf code-linux.sh code-server)
(cd bin/helpers && ln -sf browser-linux.sh browser.sh)
(cd extensions && npm install --omit=dev --no-audit --no-fund --loglevel=error)
"$PREFIX/bin/code-server" --version
echo "installed: $PREFIX/bin/code-server"
