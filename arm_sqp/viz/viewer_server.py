"""The meshcat server as a child process that stays private and never outlives its parent.

meshcat 0.3.2's own server (``meshcat.servers.zmqserver``) binds its ZeroMQ port to 127.0.0.1
but its web page to every interface (tornado's ``listen(port)`` with no address), and nothing
ends it when the Python process that started it is killed: it runs in a new session, and the
``atexit`` hook that kills it does not run on SIGTERM, SIGHUP or SIGKILL.

This module starts the same bridge (``ZMQWebSocketBridge``) with two changes:

* the web page listens on ``--host`` only (default 127.0.0.1); the ZeroMQ port, which accepts
  scene commands, always listens on 127.0.0.1;
* the child ends when its parent does: on Linux through ``prctl(PR_SET_PDEATHSIG, SIGTERM)``
  (the kernel signals the child when the parent dies, however it dies), and everywhere through
  a watchdog thread that exits once the parent's pid is gone (which also covers a parent that
  died before the ``prctl`` call).

:func:`start` runs ``python -m arm_sqp.viz.viewer_server`` and returns the process with its ZeroMQ
and web addresses; :mod:`arm_sqp.viz.viewer` uses it for every viewer it starts.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import threading
import time

LOOPBACK = "127.0.0.1"
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
"""Hosts that make the page reachable from other machines (every interface)."""
_PR_SET_PDEATHSIG = 1
_WATCH_PERIOD_S = 0.5


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the parent dies; watch the parent pid as well."""
    libc_name = ctypes.util.find_library("c")
    if sys.platform.startswith("linux") and libc_name:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(libc_name, use_errno=True).prctl(
                _PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0
            )

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:  # re-parented: the parent is gone
                os._exit(0)
            time.sleep(_WATCH_PERIOD_S)

    if os.getppid() != parent_pid:
        os._exit(0)
    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _serve(host: str, parent_pid: int) -> None:
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class _Bridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port, **kwargs):
                return listen(port, address=host, **kwargs)

            app.listen = listen_on_host
            return app

    bridge = _Bridge(host=LOOPBACK)  # ZeroMQ on loopback; the page on ``host`` (above)
    shown = LOOPBACK if host in WILDCARD_HOSTS else host
    shown = f"[{shown}]" if ":" in shown else shown
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url=http://{shown}:{bridge.fileserver_port}/static/", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


def start(host: str = LOOPBACK, timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """Start a meshcat server child; ``(process, zmq_url, web_url)``.

    Parameters
    ----------
    host : str
        Address the web page listens on (default 127.0.0.1, this machine only).
    timeout : float
        Seconds to wait for the server to report its addresses [s].

    Raises
    ------
    RuntimeError
        When the child exits or stays silent before reporting its addresses.
    """
    args = [sys.executable, "-u", "-m", "arm_sqp.viz.viewer_server", "--host", host]
    args += ["--parent", str(os.getpid())]
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    proc = subprocess.Popen(  # new session: a Ctrl-C at the terminal goes to the parent only
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if "=" in line:
            key, value = line.split("=", 1)
            urls[key] = value
        if (not line and proc.poll() is not None) or time.monotonic() > deadline:
            stop(proc)
            raise RuntimeError(
                f"the meshcat server (host {host!r}) did not start (exit code {proc.returncode})"
            )
    return proc, urls["zmq_url"], urls["web_url"]


def stop(proc: subprocess.Popen | None, timeout: float = 5.0) -> None:
    """End the server child (SIGTERM, then SIGKILL after ``timeout`` [s]) and its pipe."""
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="meshcat server bound to one host")
    parser.add_argument("--host", default=LOOPBACK)
    parser.add_argument("--parent", type=int, required=True)
    args = parser.parse_args(argv)
    _serve(args.host, args.parent)


if __name__ == "__main__":
    main()
