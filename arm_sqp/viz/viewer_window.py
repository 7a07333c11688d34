"""Meshcat windows on a server: a connection that fails clearly instead of blocking, and a
window on a server this process started (meshcat 0.3.2's ``ViewerWindow`` would block forever
without a server, and leaks the first of the two sockets it opens)."""

from __future__ import annotations

import subprocess

import zmq
from meshcat.visualizer import ViewerWindow

from ..errors import InputError


def connect(zmq_url: str, timeout: float = 3.0) -> ViewerWindow:
    """Window on a running server; fails clearly, instead of blocking, when none answers.

    ``ViewerWindow(zmq_url, start_server=False, ...)`` would block forever without a server,
    and leaks the first of the two sockets it opens.
    """
    socket = zmq.Context.instance().socket(zmq.REQ)
    socket.setsockopt(zmq.LINGER, 0)
    socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
    try:
        socket.connect(zmq_url)
        socket.send(b"url")
        web_url = socket.recv().decode("utf-8")
    except zmq.ZMQError as exc:
        raise InputError(
            f"no meshcat server answered at zmq_url={zmq_url!r} within {timeout} s ({exc}); "
            "start one with `meshcat-server` or pass zmq_url=None to start one here"
        ) from exc
    finally:
        socket.close()
    return window_on(zmq_url, web_url, None)


def window_on(zmq_url: str, web_url: str, proc: subprocess.Popen | None) -> ViewerWindow:
    """A meshcat window on the server at ``zmq_url`` (``proc``: the child that runs it)."""
    window = ViewerWindow.__new__(ViewerWindow)
    window.server_proc, window.zmq_url, window.web_url = proc, zmq_url, web_url
    window.connect_zmq()
    return window


__all__ = ["connect", "window_on"]
