"""Tests of tools/vcan-vm, the qemu micro-VM that gives the bench a real SocketCAN vcan0.

Policy (booting costs 10-30 s under TCG):
- The no-boot tests (help text, the "VM unavailable" exit code 125) always run.
- The tests that boot a VM run when BEIPS_VCAN_VM=1 (then a missing qemu is a failure, not a skip),
  or by default when qemu-system-x86_64 is installed AND the kernel/initramfs cache exists
  (`tools/vcan-vm --prepare` or any earlier run, e.g. tools/ci-vcan.sh); BEIPS_VCAN_VM=0 skips them.
  They never run inside the VM itself (VCAN_VM=1), and are not socketcan-marked for that reason.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "vcan-vm"
CACHE = Path(os.environ.get("VCAN_VM_CACHE") or ROOT / ".cache" / "vcan-vm")
RUN_TIMEOUT = 600


def _vm_skip_reason() -> str | None:
    flag = os.environ.get("BEIPS_VCAN_VM", "")
    if os.environ.get("VCAN_VM") == "1":
        return "already inside the vcan VM"
    if flag == "0":
        return "BEIPS_VCAN_VM=0"
    if flag == "1":
        return None
    if not shutil.which("qemu-system-x86_64"):
        return "qemu-system-x86_64 not installed (set BEIPS_VCAN_VM=1 to require the VM)"
    if not any((CACHE / "kernels").glob("*/initramfs-*.cpio")):
        return "no vcan-vm kernel cache (run tools/vcan-vm --prepare, or set BEIPS_VCAN_VM=1)"
    return None


needs_vm = pytest.mark.skipif(_vm_skip_reason() is not None, reason=_vm_skip_reason() or "")


def _qemu_pids_mentioning(text: str) -> list[int]:
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
            stat = (p / "stat").read_text()
        except OSError:
            continue
        state = stat.rsplit(")", 1)[-1].split()[0]
        if "qemu-system" in cmd and text in cmd and state != "Z":
            pids.append(int(p.name))
    return pids


def _vm(args: list[str], share: Path | None = None, env: dict | None = None, timeout: float = RUN_TIMEOUT):
    cmd = [sys.executable, str(TOOL)]
    if share is not None:
        cmd += ["--share", str(share)]
    return subprocess.run(cmd + args, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def test_help_runs_without_a_vm():
    r = _vm(["--help"], timeout=60)
    assert r.returncode == 0, r.stderr
    assert "--timeout" in r.stdout and "125" in r.stdout


def test_missing_qemu_is_a_distinct_exit_code():
    r = _vm(["--", "true"], env={"VCAN_VM_QEMU": "/nonexistent/qemu-system-x86_64"}, timeout=60)
    assert r.returncode == 125, (r.returncode, r.stderr)
    assert "qemu-system-x86_64 not found" in r.stderr and "apt-get install" in r.stderr


# Runs inside the VM: a python-can socketcan round trip on vcan0, can-utils interop, a file in the
# share, environment markers, and a deliberate non-zero exit status.
GUEST = textwrap.dedent(r"""
    import os, shutil, subprocess, sys, can
    FRAME_ID, DATA = 0x1A5, bytes([0x11, 0x22, 0x33, 0x44, 0x55])
    with can.Bus(interface="socketcan", channel="vcan0") as rx, \
         can.Bus(interface="socketcan", channel="vcan0") as tx:
        tx.send(can.Message(arbitration_id=FRAME_ID, data=DATA, is_extended_id=False))
        m = rx.recv(10)
        print("RX", None if m is None else f"{m.arbitration_id:x} {bytes(m.data).hex()} {m.channel}")
        if shutil.which("cansend"):
            subprocess.run(["cansend", "vcan0", "0C0FFEE0#CAFE"], check=True, timeout=20)
            m = rx.recv(10)
            print("CANSEND-RX", None if m is None else f"{m.arbitration_id:x} {m.is_extended_id} {bytes(m.data).hex()}")
        else:
            print("NO-CAN-UTILS")
    share = os.environ["VCAN_VM_SHARE"]
    with open(os.path.join(share, "from-vm.txt"), "w") as f:
        f.write(f"{FRAME_ID:x} {DATA.hex()} VCAN_VM={os.environ.get('VCAN_VM')} HOME={os.environ['HOME']}\n")
    print("cwd", os.getcwd())
    print("to-stderr", file=sys.stderr)
    sys.exit(42)
""")


def _share_for(tmp_path: Path) -> Path:
    """The guest hides the host's /tmp: a checkout under /tmp must itself be the share to be visible."""
    return ROOT if str(ROOT).startswith(("/tmp/", "/run/", "/dev/shm/")) else tmp_path


@needs_vm
@pytest.mark.slow
@pytest.mark.long            # make test boots the VM and runs the SocketCAN tests in it on every run
def test_vcan_round_trip_status_and_share(tmp_path):
    share = _share_for(tmp_path)
    r = _vm(["--", sys.executable, "-c", GUEST], share=share)
    msg = f"rc={r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    assert r.returncode == 42, msg                         # a failing command's status comes back
    assert "RX 1a5 1122334455 vcan0" in r.stdout, msg     # the frame went round the kernel's vcan0
    if "NO-CAN-UTILS" not in r.stdout:
        assert "CANSEND-RX c0ffee0 True cafe" in r.stdout, msg
    assert f"cwd {ROOT}" in r.stdout, msg                  # same working directory inside
    assert "to-stderr" in r.stderr and "to-stderr" not in r.stdout, msg
    assert "@@VCANVM" not in r.stdout, msg                 # console markers stay out of the output
    written = (share / "from-vm.txt").read_text()
    (share / "from-vm.txt").unlink()
    assert written == "1a5 1122334455 VCAN_VM=1 HOME=/tmp/home\n"
    assert _qemu_pids_mentioning(str(share)) == []         # qemu is gone


@needs_vm
@pytest.mark.slow
def test_timeout_kills_the_vm(tmp_path):
    share = _share_for(tmp_path)
    r = _vm(["--timeout", "4", "--", "sleep", "600"], share=share, timeout=120)
    assert r.returncode == 124, (r.returncode, r.stderr)
    assert "timeout" in r.stderr
    assert _qemu_pids_mentioning(str(share)) == []
