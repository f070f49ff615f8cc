#!/usr/bin/env bash
# Build the topology PREFIX (see lib.sh). Safe to re-run: an existing PREFIX topology is removed first.
# Prints one line per host: HOST NAMESPACE ADDRESS.
#   usage: create.sh PREFIX
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"
"$HERE/remove.sh" "$PREFIX" >/dev/null
trap 'status=$?; [[ $status -ne 0 ]] && "$HERE/remove.sh" "$PREFIX" >/dev/null 2>&1; exit $status' EXIT
ip netns add "$(sw)"
ip -n "$(sw)" link set lo up
ip -n "$(sw)" link add br0 type bridge
ip -n "$(sw)" link set br0 up
for h in "${HOSTS[@]}"; do
    n="$(ns "$h")"
    ip netns add "$n"
    ip -n "$n" link set lo up
    ip -n "$(sw)" link add "h-$h" type veth peer name eth0 netns "$n"
    ip -n "$(sw)" link set "h-$h" master br0 up
    ip -n "$n" addr add "${ADDR[$h]}/$SUBNET_BITS" dev eth0
    ip -n "$n" link set eth0 up
    # A TCP connect begun while the link is cut retransmits its SYN after 1, 2, 4, 8, 16... s; with 2 retries it
    # gives up after 7 s and Zenoh's own retry (every <= 4 s, router config) redials at once after a heal,
    # instead of waiting for the kernel's next SYN up to a minute later. Recommended on field hosts too.
    ip netns exec "$n" sysctl -q -w net.ipv4.tcp_syn_retries=2
    echo "$h $n ${ADDR[$h]}"
done
