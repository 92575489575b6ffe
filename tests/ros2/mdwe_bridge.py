"""Run inside a private network namespace: `slipd ros2-bridge` under
PR_SET_MDWE (the kernel's own refusal of writable-executable memory, what
systemd's MemoryDenyWriteExecute= enforces with a seccomp filter), for a
few seconds with its DDS endpoints up. Prints one JSON line.

Usage: python mdwe_bridge.py WORKDIR
Not a test module itself; tests/ros2/test_bridge_parts.py runs it.
"""

from __future__ import annotations

import ctypes
import json
import mmap
import os
import signal
import sys
import threading
from pathlib import Path

PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 1


def main(work: Path) -> dict:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
        return {"skip": f"PR_SET_MDWE: {os.strerror(ctypes.get_errno())}"}
    out: dict = {}
    try:
        mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
        out["wx_refused"] = False
    except OSError:
        out["wx_refused"] = True
    cfg = work / "bridge.toml"
    cfg.write_text(f'[socket]\npath = "{work / "none.sock"}"\n[ros2]\ndomain_id = 12\n')
    threading.Timer(3.0, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
    from slipd.cli import main as cli

    out["rc"] = cli(["ros2-bridge", "--config", str(cfg)])
    return out


if __name__ == "__main__":
    work = Path(sys.argv[1])
    work.mkdir(parents=True, exist_ok=True)
    os.environ.pop("CYCLONEDDS_URI", None)
    res = main(work)
    print(json.dumps(res), flush=True)
