#!/usr/bin/env bash
# Run a command on HOST of topology PREFIX (ip netns exec), e.g.
#   run.sh t1 base .venv/bin/swarm router --zenoh-config certs/router.json5 --listen tls/10.77.0.1:7447
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"; check_host "${2:-}"
n="$(ns "$2")"
shift 2
exec ip netns exec "$n" "$@"
