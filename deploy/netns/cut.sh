#!/usr/bin/env bash
# Cut HOST's link: its bridge port stops forwarding, silently, both ways (the carrier stays up, as when a radio
# goes out of range: no error tells either side, only the Zenoh lease notices).
#   usage: cut.sh PREFIX HOST
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"; check_host "${2:-}"
ns_exists "$(sw)" || die "no topology '$PREFIX' (run create.sh first)"
bridge -n "$(sw)" link set dev "h-$2" state 0
