#!/usr/bin/env bash
# Delay and loss on HOST's link, both directions: DELAY_MS each way, LOSS_PCT of packets dropped each way.
# `impair.sh PREFIX HOST clear` removes them. Safe to re-run (a new impairment replaces the old one).
# With the kernel's netem qdisc (CONFIG_NET_SCH_NETEM) it is tc netem on both ends of HOST's veth pair.
# Without it, wire.py (a userspace netem) is spliced into the link inside the switch namespace:
#   h-HOST -- bridge l-HOST -- TAP wa-HOST ==wire.py== TAP wb-HOST -- br0
# Set NETNS_IMPAIR=netem or NETNS_IMPAIR=wire to force one (netem exits 3 when the kernel has none).
#   usage: impair.sh PREFIX HOST DELAY_MS LOSS_PCT [SEED] | impair.sh PREFIX HOST clear
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$HERE/lib.sh"
PREFIX="${1:-}"; check_prefix "$PREFIX"; check_host "${2:-}"
ns_exists "$(sw)" || die "no topology '$PREFIX' (run create.sh first)"
HOST="$2"
SW="$(sw)"
STATE="$(state_dir)"
mkdir -p "$STATE"
ends=("$SW h-$HOST" "$(ns "$HOST") eth0")

clear_netem() {
    local e n dev
    for e in "${ends[@]}"; do
        read -r n dev <<<"$e"
        tc -n "$n" qdisc del dev "$dev" root 2>/dev/null || true
    done
}

clear_wire() {
    local pidf="$STATE/wire-$HOST.pid" pid
    if [[ -f "$pidf" ]]; then
        pid="$(cat "$pidf")"
        kill -TERM "$pid" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.05; done
        kill -KILL "$pid" 2>/dev/null || true
        rm -f "$pidf"
    fi
    if ip -n "$SW" link show "l-$HOST" >/dev/null 2>&1; then
        ip -n "$SW" link set "h-$HOST" nomaster
        ip -n "$SW" link del "l-$HOST"
        ip -n "$SW" link set "h-$HOST" master br0 up
    fi
}

netem() {
    local e n dev err
    for e in "${ends[@]}"; do
        read -r n dev <<<"$e"
        if ! err="$(tc -n "$n" qdisc replace dev "$dev" root netem delay "${1}ms" loss "${2}%" 2>&1)"; then
            clear_netem
            if grep -qi "unknown" <<<"$err"; then
                echo "netns: this kernel has no netem qdisc (CONFIG_NET_SCH_NETEM): $err" >&2
                return 3
            fi
            die "tc on $n $dev: $err"
        fi
    done
}

wire() {
    local state port_state log="$STATE/wire-$HOST.log"
    # keep the port's forwarding state (a cut link stays cut while impaired)
    port_state="$(bridge -n "$SW" link show dev "h-$HOST" | grep -o 'state [a-z]*' | awk '{print $2}')"
    ip netns exec "$SW" python3 "$HERE/wire.py" "wa-$HOST" "wb-$HOST" "$1" "$2" ${3:+"$3"} >"$log" 2>&1 &
    echo $! >"$STATE/wire-$HOST.pid"
    for _ in $(seq 100); do grep -q ready "$log" 2>/dev/null && break; sleep 0.05; done
    grep -q ready "$log" || { cat "$log" >&2; clear_wire; die "wire.py did not start"; }
    ip -n "$SW" link add "l-$HOST" type bridge
    ip -n "$SW" link set "l-$HOST" up
    ip -n "$SW" link set "h-$HOST" nomaster
    ip -n "$SW" link set "h-$HOST" master "l-$HOST" up
    ip -n "$SW" link set "wa-$HOST" master "l-$HOST" up
    ip -n "$SW" link set "wb-$HOST" master br0 up
    [[ "$port_state" == "disabled" ]] && bridge -n "$SW" link set dev "h-$HOST" state 0
    return 0
}

if [[ "${3:-}" == "clear" ]]; then
    clear_netem
    clear_wire
    exit 0
fi
[[ "${3:-}" =~ ^[0-9]+$ && "${4:-}" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "usage: impair.sh PREFIX HOST DELAY_MS LOSS_PCT [SEED]"
[[ -z "${5:-}" || "${5:-}" =~ ^[0-9]+$ ]] || die "SEED must be a number"
clear_wire
case "${NETNS_IMPAIR:-auto}" in
    netem) netem "$3" "$4" ;;
    wire) clear_netem; wire "$3" "$4" "${5:-}" ;;
    auto)
        status=0
        netem "$3" "$4" 2>/dev/null || status=$?
        if [[ $status -eq 3 ]]; then wire "$3" "$4" "${5:-}"; elif [[ $status -ne 0 ]]; then exit $status; fi
        ;;
    *) die "NETNS_IMPAIR must be netem, wire or auto" ;;
esac
