"""The live viewer stays private and leaves nothing behind, checked on real processes: the
listening addresses of the meshcat server child are read from /proc/net/tcp and tcp6, and a
real SIGTERM, SIGHUP or SIGKILL goes to the process that started it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from arm_sqp import Arm, InputError
from arm_sqp.cli.closed_loop_outputs import check_host
from arm_sqp.viz.viewer import ArmViewer

pytestmark = pytest.mark.skipif(
    not Path("/proc/net/tcp").exists(), reason="needs Linux /proc to read listening sockets"
)
ROOT = str(Path(__file__).resolve().parents[1])
LISTEN = "0A"


def _address(hex_address: str) -> tuple[str, int]:
    """``("127.0.0.1", 7000)`` from /proc/net/tcp's ``0100007F:1B58`` (or the tcp6 form)."""
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        return ".".join(str(b) for b in raw[::-1]), int(port, 16)
    words = [raw[i : i + 4][::-1] for i in range(0, 16, 4)]  # four little-endian words
    import ipaddress

    return str(ipaddress.IPv6Address(b"".join(words))), int(port, 16)


def listening(pid: int) -> list[tuple[str, int]]:
    """Addresses the process ``pid`` listens on (TCP, v4 and v6)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == LISTEN and cols[9] in inodes:
                out.append(_address(cols[1]))
    return sorted(out)


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not alive(pid):
            return True
        time.sleep(0.05)
    return False


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (ROOT, env.get("PYTHONPATH")) if p)
    return env


HOLDER = """
import sys, time
from arm_sqp import Arm
from arm_sqp.viz.viewer import ArmViewer
viewer = ArmViewer(Arm.from_urdf())
print(viewer.server_proc.pid, flush=True)
time.sleep(120)
"""


@pytest.fixture
def holder():
    """A Python process holding a live viewer; yields ``(process, server pid)``."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER], stdout=subprocess.PIPE, text=True, env=_env()
    )
    try:
        line = proc.stdout.readline()
        assert line.strip().isdigit(), f"holder did not start a viewer: {line!r}"
        yield proc, int(line)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stdout.close()


def test_server_listens_on_loopback_only(holder):
    _, server = holder
    addresses = listening(server)
    assert len(addresses) >= 2, addresses  # the ZeroMQ port and the web page
    assert {host for host, _ in addresses} == {"127.0.0.1"}, addresses


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_server_ends_when_its_parent_is_killed(holder, signum):
    proc, server = holder
    assert alive(server)
    os.kill(proc.pid, signum)  # a plain Python process: no handler, no atexit
    proc.wait(timeout=10)
    assert wait_gone(server), f"meshcat server {server} outlived its parent ({signum.name})"


def test_arm_sqp_sigterm_ends_the_viewer_and_exits_143():
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "arm_sqp.cli", "closed-loop", "--model", "closed-form",
            "--N", "20", "--meshcat", "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        env=_env(),
    )  # fmt: skip
    try:
        line = proc.stderr.readline()  # with --json the URL goes to stderr
        assert line.startswith("meshcat viewer at http://127.0.0.1:"), line
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        servers = [int(c) for c in children if alive(int(c))]
        assert len(servers) == 1, children
        (server,) = servers
        assert {h for h, _ in listening(server)} == {"127.0.0.1"}
        proc.send_signal(signal.SIGTERM)  # while the animation plays
        code = proc.wait(timeout=20)
        rest = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 128 + signal.SIGTERM
    assert rest.strip().splitlines() == ["arm-sqp: terminated by SIGTERM"], rest
    assert wait_gone(server, timeout=2.0)  # ended on the way out, not by the watchdog


def test_host_opens_the_page_deliberately_with_a_warning(capsys):
    with ArmViewer(Arm.from_urdf(), host="0.0.0.0") as viewer:
        addresses = listening(viewer.server_proc.pid)
        web_port = int(viewer.url.rsplit(":", 1)[1].split("/")[0])
        assert ("0.0.0.0", web_port) in addresses
        others = [a for a in addresses if a[1] != web_port]
        assert others and {h for h, _ in others} == {"127.0.0.1"}  # ZeroMQ stays private
        assert viewer.url.startswith("http://127.0.0.1:")
    assert check_host("0.0.0.0", meshcat=True) == "0.0.0.0"
    assert "warning: the Meshcat page will listen on 0.0.0.0" in capsys.readouterr().err
    assert check_host(None, meshcat=True) == "127.0.0.1"
    assert check_host("127.0.0.1", meshcat=True) == "127.0.0.1"
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    "host, meshcat, message",
    [("example.com", True, "not an IP address"), ("0.0.0.0", False, "with --meshcat")],
)
def test_bad_host_is_refused(host, meshcat, message):
    with pytest.raises(InputError, match=message):
        check_host(host, meshcat)
