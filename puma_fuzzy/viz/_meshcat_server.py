"""A meshcat server bound to 127.0.0.1, owned by the Python process that starts it (internal).

meshcat 0.3.2 serves its web page and WebSocket with ``tornado`` ``listen(port)`` on
ALL interfaces, pipes its server's stderr without reading it, leaves the server
running when its parent is killed, and answers ``capture_image`` / ``wait`` only
once a browser connects (blocking every client meanwhile). This module fixes all
four for the toolkit:

- :class:`MeshcatServer` (parent side) starts ``python -m puma_fuzzy.viz._meshcat_server``
  in its own session, with stderr to a log file and stdout read once (the two
  URLs) then closed; it stops the child at :meth:`MeshcatServer.stop` or
  interpreter exit (``atexit``).
- The child (``main``) forces every ``listen`` to ``address="127.0.0.1"``, binds
  ZeroMQ to 127.0.0.1, and exits on its own when its parent goes away: end of
  file on its stdin pipe (the kernel closes the pipe whatever way the parent
  died, ``kill -9`` included) or a change of ``os.getppid()``.
- The child answers ``wait`` and ``capture_image`` within a deadline the client
  gives, replying ``error: ...`` instead of blocking when no browser is connected.
- :class:`LiveWindow` is a meshcat ``ViewerWindow`` whose ZeroMQ requests time out
  with :class:`~puma_fuzzy.errors.ViewerError` instead of hanging.

Only meshcat, tornado and pyzmq are needed, and only in this module.
"""

from __future__ import annotations

import atexit
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from ..errors import MissingDependencyError, ViewerError

HOST = "127.0.0.1"
"""The only address the toolkit's meshcat server listens on."""

_READY_PREFIX = "PUMA_FUZZY_MESHCAT_READY "


def require_meshcat() -> Any:
    """Import and return ``meshcat``, or raise MissingDependencyError saying what to install."""
    import warnings

    try:
        with warnings.catch_warnings():
            # meshcat 0.3.2 imports zmq.eventloop.ioloop, deprecated since pyzmq 17
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.servers.zmqserver  # noqa: F401 (tornado, pyzmq)
    except ImportError as exc:
        raise MissingDependencyError(
            f"the meshcat viewer needs the 'meshcat' package (with tornado and pyzmq); "
            f"import failed with: {exc}. Install it with: pip install 'meshcat>=0.3.2'"
        ) from exc
    return meshcat


# --------------------------------------------------------------------------- child side


def _make_bridge_class() -> type:
    """Build the bridge subclass lazily (meshcat imports tornado and zmq)."""
    import tornado.web
    from meshcat.servers.zmqserver import (
        VIEWER_ROOT,
        StaticFileHandlerNoCache,
        WebSocketHandler,
        ZMQWebSocketBridge,
    )

    from ._page import live_page

    class PageHandler(tornado.web.RequestHandler):
        """The viewer page with the toolkit's title, legend and time readout."""

        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.write(live_page())

    class LoopbackBridge(ZMQWebSocketBridge):
        """meshcat's ZMQ/WebSocket bridge with deadlines on the browser-dependent commands.

        Extra ZeroMQ commands (first frame):
        - ``n_clients``: reply the number of connected browsers.
        - ``wait_for <seconds>``: reply ``ok`` when a browser is connected, or
          ``error: ...`` after the deadline.
        - ``capture_image <seconds>`` (a 2nd frame with the deadline, else 10 s):
          forward to the browsers and reply with the PNG bytes, or ``error: ...``
          right away when none is connected, or after the deadline.
        """

        def __init__(self, *args: Any, **kwargs: Any):
            self._pending_image = False
            self._image_timer: Any = None
            super().__init__(*args, **kwargs)

        def make_app(self) -> Any:
            """Build meshcat's app, with ``/static/`` serving the toolkit's page."""
            return tornado.web.Application(
                [
                    (r"/static/(?:index\.html)?", PageHandler),
                    (
                        r"/static/(.*)",
                        StaticFileHandlerNoCache,
                        {"path": VIEWER_ROOT, "default_filename": "index.html"},
                    ),
                    (r"/", WebSocketHandler, {"bridge": self}),
                ]
            )

        def _reply(self, data: bytes) -> None:
            # Through the stream, not the raw socket: a raw send from a timer callback
            # leaves ZMQStream's edge-triggered poller unaware of the next request.
            self.zmq_stream.send(data)

        def handle_zmq(self, frames: list) -> None:
            cmd = frames[0].decode("utf-8")
            if cmd == "n_clients":
                self._reply(str(len(self.websocket_pool)).encode())
            elif cmd.startswith("wait_for"):
                deadline = time.monotonic() + float(cmd.split()[1])
                self._wait_until(deadline)
            elif cmd == "wait":
                # meshcat's own unbounded wait: bounded here too (60 s).
                self._wait_until(time.monotonic() + 60.0)
            elif cmd == "get_scene":
                # the standalone page with the toolkit's overlay (meshcat's has none)
                self._reply(self._scene_page().encode("utf-8"))
            elif cmd.startswith("capture_image"):
                parts = cmd.split()
                timeout = float(parts[1]) if len(parts) > 1 else 10.0
                if not self.websocket_pool:
                    self._reply(b"error: no browser is connected to the meshcat server")
                    return
                self._pending_image = True
                payload = frames[-1]
                for websocket in self.websocket_pool:
                    websocket.write_message(payload, binary=True)
                self._image_timer = self.ioloop.call_later(timeout, self._image_timed_out)
            else:
                super().handle_zmq(frames)

        def _scene_page(self) -> str:
            from meshcat.servers.tree import walk

            from .viewer import _standalone_html

            blobs: list[bytes] = []
            for node in walk(self.tree):
                for blob in (node.object, *node.properties, node.transform, node.animation):
                    if blob is not None:
                        blobs.append(blob)
            return _standalone_html(blobs)

        def _wait_until(self, deadline: float) -> None:
            if self.websocket_pool:
                self._reply(b"ok")
            elif time.monotonic() >= deadline:
                self._reply(b"error: no browser connected before the deadline")
            else:
                self.ioloop.call_later(0.1, lambda: self._wait_until(deadline))

        def _image_timed_out(self) -> None:
            if self._pending_image:
                self._pending_image = False
                self._reply(b"error: the browser did not send an image before the deadline")

        def send_image(self, data: str) -> None:
            if not self._pending_image:
                return  # late image after a timeout: the request was already answered
            import base64

            self._pending_image = False
            if self._image_timer is not None:
                self.ioloop.remove_timeout(self._image_timer)
            _, img_code = data.split(",", 1)
            self._reply(base64.b64decode(img_code))

    return LoopbackBridge


def _watch_parent(parent_pid: int, log_path: str | None) -> None:
    """Exit this process when the parent dies: EOF on stdin or a new parent pid."""

    def leave() -> None:
        if log_path:  # the parent, gone, cannot delete it
            try:
                os.unlink(log_path)
            except OSError:
                pass
        os._exit(0)

    def stdin_eof() -> None:
        try:
            while sys.stdin.buffer.read(1024):
                pass
        except (OSError, ValueError):
            pass
        leave()

    def ppid_changed() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        leave()

    threading.Thread(target=stdin_eof, daemon=True).start()
    threading.Thread(target=ppid_changed, daemon=True).start()


def main(argv: list[str] | None = None) -> None:
    """Run the server (``python -m puma_fuzzy.viz._meshcat_server --parent-pid PID``)."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent-pid", type=int, required=True)
    parser.add_argument("--log-path", default=None)
    args = parser.parse_args(argv)
    _watch_parent(args.parent_pid, args.log_path)

    import tornado.web

    original_listen = tornado.web.Application.listen

    def listen_loopback(self: Any, port: int, address: str = HOST, **kwargs: Any) -> Any:
        return original_listen(self, port, address=HOST, **kwargs)

    tornado.web.Application.listen = listen_loopback  # type: ignore[method-assign,assignment]

    bridge = _make_bridge_class()(host=HOST)
    ready = {"zmq_url": bridge.zmq_url, "web_url": bridge.web_url, "pid": os.getpid()}
    sys.stdout.write(_READY_PREFIX + json.dumps(ready) + "\n")
    sys.stdout.flush()
    # Nothing more goes to the parent's pipe: it reads one line, then closes it.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (lives as long as the process)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


# -------------------------------------------------------------------------- parent side


class MeshcatServer:
    """A meshcat server subprocess listening on 127.0.0.1 only.

    Attributes:
        zmq_url: ``tcp://127.0.0.1:<port>`` for the Python clients.
        web_url: ``http://127.0.0.1:<port>/static/`` for the browser.
        pid: process id of the server.
        log_path: file receiving the server's stderr (deleted when the server stops).

    Args:
        timeout: seconds to wait for the server to announce its URLs.

    Raises:
        MissingDependencyError: meshcat (tornado, pyzmq) cannot be imported.
        ViewerError: the server did not start within ``timeout``.

    """

    def __init__(self, timeout: float = 20.0):
        require_meshcat()
        if not timeout > 0:
            raise ViewerError(f"timeout must be > 0 s; got {timeout!r}")
        fd, log_name = tempfile.mkstemp(prefix="puma_fuzzy-meshcat-", suffix=".log")
        self.log_path = Path(log_name)
        package_parent = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (package_parent, env.get("PYTHONPATH", "")) if p
        )
        env["PYTHONUNBUFFERED"] = "1"
        with os.fdopen(fd, "wb") as log:
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "puma_fuzzy.viz._meshcat_server",
                    "--parent-pid",
                    str(os.getpid()),
                    "--log-path",
                    str(self.log_path),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log,
                env=env,
                start_new_session=True,  # Ctrl-C in a terminal or a kernel interrupt spares it
            )
        self.pid = self._proc.pid
        atexit.register(self.stop)
        try:
            ready = self._read_ready(timeout)
        except BaseException:
            self.stop()
            raise
        self.zmq_url: str = ready["zmq_url"]
        self.web_url: str = ready["web_url"]

    def _read_ready(self, timeout: float) -> dict:
        box: dict[str, Any] = {}

        def read() -> None:
            assert self._proc.stdout is not None
            for raw in self._proc.stdout:
                line = raw.decode("utf-8", "replace").strip()
                if line.startswith(_READY_PREFIX):
                    box["ready"] = json.loads(line[len(_READY_PREFIX) :])
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(timeout)
        if "ready" not in box:
            code = self._proc.poll()
            state = f"exited with code {code}" if code is not None else "did not answer"
            raise ViewerError(
                f"the meshcat server {state} within {timeout:g} s. Its log:\n"
                f"{self._log_tail()}\nCheck that "
                f"'{sys.executable} -m puma_fuzzy.viz._meshcat_server --parent-pid 1' runs, "
                f"or pass a larger timeout"
            )
        assert self._proc.stdout is not None
        self._proc.stdout.close()  # the child writes nothing more to it
        return box["ready"]

    def _log_tail(self, n: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no log)"

    @property
    def running(self) -> bool:
        """True while the server process is alive."""
        return self._proc.poll() is None

    @property
    def web_port(self) -> int:
        """TCP port of the web page and WebSocket."""
        return int(self.web_url.rstrip("/").rsplit(":", 1)[1].split("/")[0])

    @property
    def zmq_port(self) -> int:
        """TCP port of the ZeroMQ command socket."""
        return int(self.zmq_url.rsplit(":", 1)[1])

    def stop(self) -> None:
        """Stop the server (idempotent): close its stdin, then terminate, then kill."""
        proc = self._proc
        if proc.poll() is None:
            try:
                if proc.stdin is not None:
                    proc.stdin.close()  # the child exits on EOF
                proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                proc.terminate()
                try:
                    proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        elif proc.stdin is not None and not proc.stdin.closed:
            proc.stdin.close()
        try:
            self.log_path.unlink()
        except OSError:
            pass
        try:
            atexit.unregister(self.stop)
        except Exception:  # pragma: no cover (interpreter shutdown)
            pass

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MeshcatServer(web_url={self.web_url!r}, pid={self.pid}, {state})"


def make_live_window(server: MeshcatServer, timeout: float) -> Any:
    """Return a meshcat ``ViewerWindow`` onto ``server`` whose requests time out (ViewerError)."""
    import zmq
    from meshcat.visualizer import ViewerWindow

    class LiveWindow(ViewerWindow):
        """ViewerWindow with a receive deadline on every ZeroMQ request."""

        def __init__(self) -> None:  # no server start, no print
            self.server_proc = None
            self.server = server
            self.zmq_url = server.zmq_url
            self.web_url = server.web_url
            self.timeout = timeout
            self.connect_zmq()

        def connect_zmq(self) -> None:
            self.zmq_socket = self.context.socket(zmq.REQ)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.connect(self.zmq_url)

        def request(self, frames: list[bytes], timeout: float | None = None) -> bytes:
            wait = self.timeout if timeout is None else timeout
            if not self.server.running:
                raise ViewerError(
                    f"the meshcat server (pid {self.server.pid}) has stopped; start a new "
                    f"viewer with puma_fuzzy.viewer.start_server()"
                )
            self.zmq_socket.send_multipart(frames)
            if not self.zmq_socket.poll(int(wait * 1000)):
                # A REQ socket without its reply is unusable: start a fresh one.
                self.zmq_socket.close(linger=0)
                self.connect_zmq()
                raise ViewerError(
                    f"the meshcat server at {self.zmq_url} did not answer "
                    f"{frames[0].decode()!r} within {wait:g} s"
                )
            return self.zmq_socket.recv()

        def send(self, command: Any) -> None:
            import umsgpack

            data = command.lower()
            reply = self.request(
                [data["type"].encode(), data["path"].encode(), umsgpack.packb(data)]
            )
            if reply.startswith(b"error"):
                raise ViewerError(f"the meshcat server refused {data['type']!r}: {reply!r}")

        def request_web_url(self) -> str:
            return self.request([b"url"]).decode()

        def get_scene(self) -> str:
            return self.request([b"get_scene"]).decode("utf-8")

        def n_clients(self) -> int:
            return int(self.request([b"n_clients"]))

        def wait(self, timeout: float = 10.0) -> str:  # type: ignore[override]
            reply = self.request([f"wait_for {timeout}".encode()], timeout + self.timeout)
            if reply != b"ok":
                raise ViewerError(
                    f"no browser connected to the meshcat viewer within {timeout:g} s; "
                    f"open {self.web_url} in a browser first"
                )
            return "ok"

        def get_image(self, timeout: float = 10.0) -> Any:  # type: ignore[override]
            import io

            import umsgpack
            from meshcat.commands import CaptureImage
            from PIL import Image

            data = CaptureImage().lower()
            reply = self.request(
                [f"capture_image {timeout}".encode(), b"", umsgpack.packb(data)],
                timeout + self.timeout,
            )
            if reply.startswith(b"error"):
                raise ViewerError(
                    f"cannot capture an image: {reply[7:].decode()}; open {self.web_url} "
                    f"in a browser (and keep its tab visible) first"
                )
            return Image.open(io.BytesIO(reply))

        def close(self) -> None:
            self.zmq_socket.close(linger=0)

    return LiveWindow()


if __name__ == "__main__":
    main()
