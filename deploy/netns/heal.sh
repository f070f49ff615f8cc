#!/usr/bin/env bash
# Heal HOST's link after cut.sh (its bridge port forwards again).
#   usage: heal.sh PREFIX HOST
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"; check_host "${2:-}"
ns_exists "$(sw)" || die "no topology '$PREFIX' (run create.sh first)"
bridge -n "$(sw)" link set dev "h-$2" state 3
