#!/usr/bin/env bash
# Install Debian's chromium for the web viewer's browser test (called by `make test` before the host suite).
#
# The test (tests/integration/test_web_viewer.py) drives /usr/bin/chromium with Playwright; Playwright's own
# browser download is never used. As root with apt-get the package is installed (apt lists refreshed when the
# package is not found, or when the install fails on a stale list); not root or no apt-get: this says so and
# the test is skipped with the same reason. Always exits 0: the test reports a failed install itself.
set -uo pipefail
PKGS=(chromium)

if [ -x /usr/bin/chromium ]; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "ensure-chromium: /usr/bin/chromium is missing and this is not root with apt-get: the web viewer's browser test will be skipped"
    exit 0
fi
t0=$(date +%s)
export DEBIAN_FRONTEND=noninteractive
if ! apt-cache show "${PKGS[@]}" >/dev/null 2>&1; then
    apt-get update -qq || echo "ensure-chromium: apt-get update failed; going on with the lists there are"
fi
log=$(mktemp)
trap 'rm -f "$log"' EXIT
install() { apt-get install -y -qq --no-install-recommends "${PKGS[@]}" >"$log" 2>&1; }
echo "ensure-chromium: installing ${PKGS[*]} from Debian's packages"
if ! install; then
    # a stale list gives 404s for superseded versions: refresh once and try again
    apt-get update -qq || true
    if ! install; then
        tail -n 20 "$log"
        echo "ensure-chromium: apt-get install ${PKGS[*]} failed: the web viewer's browser test will fail"
    fi
fi
[ -x /usr/bin/chromium ] && echo "ensure-chromium: $(/usr/bin/chromium --version 2>/dev/null) ready in $(( $(date +%s) - t0 )) s"
exit 0
