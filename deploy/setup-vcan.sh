#!/usr/bin/env bash
# Create a virtual CAN device (default vcan0) and bring it up. Idempotent: an existing vcan
# device of that name is only brought up. Needs root (CAP_NET_ADMIN) and the vcan module.
#
#   usage: sudo deploy/setup-vcan.sh [DEVICE]
#
# Exit codes: 0 done, 1 cannot be done here (not root, module or tool missing, name taken by
# a device that is not vcan), 2 bad arguments.
set -euo pipefail

program="setup-vcan"

die() {
    local code="$1"
    shift
    echo "${program}: error: $*" >&2
    exit "${code}"
}

usage() {
    echo "usage: $0 [DEVICE]   (DEVICE defaults to vcan0)"
}

if [[ $# -gt 1 ]]; then
    usage >&2
    exit 2
fi
if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
    usage
    exit 0
fi
device="${1:-vcan0}"
if [[ ! "${device}" =~ ^[A-Za-z][A-Za-z0-9_.-]{0,14}$ ]]; then
    die 2 "invalid device name '${device}': a letter, then letters, digits, '_', '.' or '-'," \
        "at most 15 characters"
fi

if [[ "${EUID}" -ne 0 ]]; then
    die 1 "must run as root to create ${device} (try: sudo $0 ${device})"
fi
command -v ip >/dev/null 2>&1 || die 1 "the 'ip' command is missing (install iproute2)"

is_vcan() {
    # The details line of `ip -details -oneline link show` names the link kind: "... vcan ...".
    ip -details -oneline link show dev "$1" 2>/dev/null | grep -q -E '(^|[[:space:]])vcan([[:space:]]|$)'
}

if ip link show dev "${device}" >/dev/null 2>&1; then
    is_vcan "${device}" || die 1 "${device} exists but is not a vcan device; choose another name"
else
    module_missing="install the kernel's extra modules (Debian/Ubuntu: linux-modules-extra-$(uname -r)) or enable CONFIG_CAN_VCAN"
    if [[ ! -d /sys/module/vcan ]] && command -v modprobe >/dev/null 2>&1; then
        modprobe vcan 2>/dev/null || die 1 "kernel module vcan is missing: ${module_missing}"
    fi
    if ! error_text="$(ip link add dev "${device}" type vcan 2>&1)"; then
        # Another run may have created it in the meantime; anything else is a real failure.
        if ! is_vcan "${device}"; then
            if [[ "${error_text}" == *"Unknown device type"* || "${error_text}" == *"not supported"* ]]; then
                die 1 "the kernel has no vcan support (module vcan not loaded): ${module_missing}"
            fi
            die 1 "cannot create ${device}: ${error_text}"
        fi
    fi
fi

if ! error_text="$(ip link set dev "${device}" up 2>&1)"; then
    die 1 "cannot bring ${device} up: ${error_text}"
fi
echo "${program}: ${device} is up"
