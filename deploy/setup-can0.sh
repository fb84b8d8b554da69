#!/usr/bin/env bash
# Configure a SocketCAN device (default can0) for pneusus-hil: bitrate, automatic bus-off
# restart, transmit queue length; then bring it up. Idempotent: the device is taken down,
# configured and brought up again on every run. Needs root (CAP_NET_ADMIN).
#
#   usage: sudo deploy/setup-can0.sh [--device can0] [--bitrate 500000] [--restart-ms 100]
#                                    [--txqueuelen 16]
#
# --bitrate     125000 | 250000 | 500000 | 1000000 bit/s (the bitrates of the daemon config;
#               1000 Hz control needs 1000000, see the bus budget in dbc-report)
# --restart-ms  1..60000: the controller restarts this long after bus-off (0 would leave the
#               bus off until someone restarts it by hand, so it is not accepted)
# --txqueuelen  1..1000 frames. Short on purpose: a valve command that waited more than a few
#               periods is stale, and a full queue (ENOBUFS) tells the daemon the bus is blocked.
#
# Exit codes: 0 done, 1 cannot be done here (not root, no such device, not a CAN device, ip
# failed), 2 bad arguments.
set -euo pipefail

program="setup-can0"
device="can0"
bitrate="500000"
restart_ms="100"
txqueuelen="16"

die() {
    local code="$1"
    shift
    echo "${program}: error: $*" >&2
    exit "${code}"
}

usage() {
    echo "usage: $0 [--device NAME] [--bitrate BIT_S] [--restart-ms MS] [--txqueuelen FRAMES]"
    echo "defaults: --device can0 --bitrate 500000 --restart-ms 100 --txqueuelen 16"
}

while [[ $# -gt 0 ]]; do
    case "$1" in
        -h | --help)
            usage
            exit 0
            ;;
        --device | --bitrate | --restart-ms | --txqueuelen)
            [[ $# -ge 2 ]] || die 2 "$1 needs a value"
            case "$1" in
                --device) device="$2" ;;
                --bitrate) bitrate="$2" ;;
                --restart-ms) restart_ms="$2" ;;
                --txqueuelen) txqueuelen="$2" ;;
            esac
            shift 2
            ;;
        *)
            usage >&2
            die 2 "unknown argument '$1'"
            ;;
    esac
done

in_range() { # value low high: a decimal integer without sign or leading zeros, in [low, high]
    [[ "$1" =~ ^[1-9][0-9]{0,8}$ ]] && (("$1" >= "$2" && "$1" <= "$3"))
}

[[ "${device}" =~ ^[A-Za-z][A-Za-z0-9_.-]{0,14}$ ]] ||
    die 2 "--device '${device}': a network device name such as can0 (at most 15 characters)"
case "${bitrate}" in
    125000 | 250000 | 500000 | 1000000) ;;
    *) die 2 "--bitrate '${bitrate}': allowed 125000, 250000, 500000, 1000000 (bit/s)" ;;
esac
in_range "${restart_ms}" 1 60000 || die 2 "--restart-ms '${restart_ms}': allowed 1..60000 (ms)"
in_range "${txqueuelen}" 1 1000 || die 2 "--txqueuelen '${txqueuelen}': allowed 1..1000 (frames)"

if [[ "${EUID}" -ne 0 ]]; then
    die 1 "must run as root to configure ${device} (try: sudo $0 --device ${device})"
fi
command -v ip >/dev/null 2>&1 || die 1 "the 'ip' command is missing (install iproute2)"

details="$(ip -details -oneline link show dev "${device}" 2>/dev/null)" ||
    die 1 "no such network device ${device} (is the CAN adapter connected and its driver loaded?" \
        "see: ip link show)"
if grep -q -E '(^|[[:space:]])vcan([[:space:]]|$)' <<<"${details}"; then
    die 1 "${device} is a virtual CAN device: it has no bitrate; use deploy/setup-vcan.sh"
fi
grep -q -E '(^|[[:space:]])can([[:space:]]|$)' <<<"${details}" ||
    die 1 "${device} is not a CAN device (ip -details link show dev ${device})"

run_ip() {
    local error_text
    if ! error_text="$(ip "$@" 2>&1)"; then
        die 1 "ip $*: ${error_text}"
    fi
}

run_ip link set dev "${device}" down
run_ip link set dev "${device}" type can bitrate "${bitrate}" restart-ms "${restart_ms}"
run_ip link set dev "${device}" txqueuelen "${txqueuelen}"
run_ip link set dev "${device}" up
echo "${program}: ${device} is up at ${bitrate} bit/s, restart-ms ${restart_ms}," \
    "txqueuelen ${txqueuelen}"
