#!/usr/bin/env bash
# Remove the topology PREFIX: end the processes still running in its namespaces (by their pids), then delete
# the namespaces (their veth pairs and bridge go with them). Safe to run when nothing exists.
#   usage: remove.sh PREFIX
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"
for h in "${HOSTS[@]}" sw; do
    n="$(ns "$h")"
    ns_exists "$n" || continue
    pids="$(ip netns pids "$n" 2>/dev/null || true)"
    if [[ -n "$pids" ]]; then
        kill -TERM $pids 2>/dev/null || true
        for _ in $(seq 20); do
            [[ -z "$(ip netns pids "$n" 2>/dev/null || true)" ]] && break
            sleep 0.1
        done
        pids="$(ip netns pids "$n" 2>/dev/null || true)"
        [[ -n "$pids" ]] && kill -KILL $pids 2>/dev/null || true
    fi
    ip netns del "$n"
    echo "removed $n"
done
rm -rf "$(state_dir)"
