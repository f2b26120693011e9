#!/usr/bin/env bash
# Run the socketcan-marked tests on a real SocketCAN vcan0 (called by `make test-vcan`).
#
# - Host kernel with AF_CAN and a usable vcan0 (or root + the vcan module): the tests run natively.
# - Otherwise (this CI box): install qemu & co. from Debian's packages and run them inside tools/vcan-vm.
#
# Environment: PY (default .venv/bin/python), VCAN_VM_TIMEOUT (seconds for the VM run, default 2400),
# VCAN_VM_FORCE=1 (use the VM even if the host has vcan), VCAN_VM_OPTIONAL=1 (if the VM cannot be had,
# say so and exit 0 instead of 125), PYTEST_ARGS (extra pytest args, default "tests").
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
PKGS=(qemu-system-x86 busybox-static cpio xz-utils zstd can-utils)
PYTEST=("$PY" -m pytest -q -p no:cacheprovider -m socketcan ${PYTEST_ARGS:-tests})

finish() {  # pytest exit 5 = no tests collected: not a failure while the socketcan tests do not exist yet
    local rc=$1
    if [ "$rc" -eq 5 ]; then
        echo "ci-vcan: no socketcan-marked tests were collected (pytest exit 5); treating as success"
        rc=0
    fi
    exit "$rc"
}

native_vcan() {
    "$PY" - <<'EOF' 2>/dev/null || return 1
import socket
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.close()
EOF
    if ! ip link show vcan0 >/dev/null 2>&1; then
        { modprobe vcan 2>/dev/null; ip link add dev vcan0 type vcan && ip link set up vcan0; } >/dev/null 2>&1 || return 1
    fi
    ip link set up vcan0 >/dev/null 2>&1
    ip link show vcan0 | grep -q 'UP' || return 1
}

if [ "${VCAN_VM_FORCE:-0}" != 1 ] && native_vcan; then
    echo "ci-vcan: host has SocketCAN and vcan0: running the socketcan tests natively"
    "${PYTEST[@]}"
    finish $?
fi

missing=()
for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
t0=$(date +%s)
# apt's lists are refreshed in any case: the kernel package tools/vcan-vm downloads must be current.
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get update -qq || echo "ci-vcan: apt-get update failed; going on with the lists there are"
    if [ ${#missing[@]} -gt 0 ]; then
        echo "ci-vcan: installing ${missing[*]}"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
            || echo "ci-vcan: apt-get install ${missing[*]} failed"
    fi
elif [ ${#missing[@]} -gt 0 ]; then
    echo "ci-vcan: missing Debian packages ${missing[*]} and not root/no apt-get to install them"
fi
echo "ci-vcan: packages ready in $(( $(date +%s) - t0 )) s"

tools/vcan-vm --timeout "${VCAN_VM_TIMEOUT:-2400}" -- "${PYTEST[@]}"
rc=$?
if [ "$rc" -eq 125 ] && [ "${VCAN_VM_OPTIONAL:-0}" = 1 ]; then
    echo "ci-vcan: the vcan VM cannot be had here (see above); VCAN_VM_OPTIONAL=1, so the socketcan tests are skipped"
    exit 0
fi
finish "$rc"
