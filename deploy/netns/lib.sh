# Shared by the netns scripts: names and addresses of one topology, chosen by its prefix.
#   PREFIX (argument 1): 1-8 lowercase letters or digits, unique per run, so parallel runs never clash.
# Namespaces: PREFIX-sw (the radio: one bridge), PREFIX-base (router, coordinator, viewer), PREFIX-rob1 and
# PREFIX-rob2 (a router and agents each), PREFIX-sim (the simulator). Each host has eth0 in 10.77.0.0/24 and
# lo; its link is a veth pair whose other end, h-HOST, is a port of the bridge br0 in PREFIX-sw. Nothing is
# created in the root namespace.
set -euo pipefail

HOSTS=(base rob1 rob2 sim)
declare -A ADDR=([base]=10.77.0.1 [rob1]=10.77.0.11 [rob2]=10.77.0.12 [sim]=10.77.0.20)
SUBNET_BITS=24

die() { echo "netns: $*" >&2; exit 2; }

check_prefix() {
    [[ "${1:-}" =~ ^[a-z0-9]{1,8}$ ]] || die "prefix must be 1-8 lowercase letters or digits, got '${1:-}'"
}

check_host() {
    local h
    for h in "${HOSTS[@]}"; do [[ "$h" == "${1:-}" ]] && return 0; done
    die "unknown host '${1:-}': expected one of ${HOSTS[*]}"
}

ns() { echo "$PREFIX-$1"; }            # the namespace of a host (or of the switch: sw)
sw() { echo "$PREFIX-sw"; }
ns_exists() { ip netns list | awk '{print $1}' | grep -qx "$1"; }
state_dir() { echo "/run/demining-netns/$PREFIX"; }   # pid files and logs of the topology's helpers
