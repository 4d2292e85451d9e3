"""The meshcat server of the live viewer, bound where it is told (127.0.0.1 by default).

meshcat 0.3.2's own server (``meshcat.servers.zmqserver``) listens for HTTP on every interface
and moves to the next port when its port is busy. This one runs meshcat's bridge with the HTTP
socket bound to one address and port (0: any free port), its ZeroMQ control socket on
127.0.0.1 only, and stops when its parent goes away (end of its stdin) or on SIGINT, SIGTERM
or SIGHUP. :func:`start` runs it as a child process and returns once it listens.

``--index FILE`` serves that file's text as the page (``/static/``) instead of meshcat's own
``index.html`` (the viewer adds its panel to it); the file is read once, at the start.

Protocol with the parent (stdout, one line each): ``zmq_url=...`` and ``web_url=...``, or
``error=...`` and a non-zero exit.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading

from ..errors import DependencyError, HandModelError

LOOPBACK = "127.0.0.1"
_START_TIMEOUT_S = 60.0


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def _run(host: str, port: int, index: str | None = None) -> int:
    import errno

    import tornado.httpserver
    import tornado.netutil
    import tornado.routing
    import tornado.web
    import zmq
    from meshcat.servers import zmqserver

    page = None
    if index is not None:
        try:
            with open(index, encoding="utf-8") as f:
                page = f.read()
        except OSError as exc:
            print(f"error=cannot read the page {index} ({exc.strerror})", flush=True)
            return 3

    class Index(tornado.web.RequestHandler):
        def get(self):
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")
            self.write(page)

    try:
        sockets = tornado.netutil.bind_sockets(port, address=host)
    except OSError as exc:
        why = "is in use" if exc.errno == errno.EADDRINUSE else f"cannot be bound ({exc.strerror})"
        print(f"error=port {port} on {host} {why}", flush=True)
        return 3
    except Exception as exc:  # e.g. socket.gaierror for an unknown host name
        print(f"error=cannot listen on {host!r} ({type(exc).__name__})", flush=True)
        return 3
    real_port = sockets[0].getsockname()[1]

    class Bridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            if page is not None:  # our page first; meshcat's handlers serve the rest
                app.wildcard_router.rules.insert(
                    0, tornado.routing.Rule(
                        tornado.routing.PathMatches(r"/static/(?:index\.html)?"), Index
                    )
                )  # fmt: skip

            def listen(_port, **kwargs):
                server = tornado.httpserver.HTTPServer(app, **kwargs)
                server.add_sockets(sockets)
                return server

            app.listen = listen
            return app

    bridge = Bridge(zmq_url=f"tcp://{LOOPBACK}:*", host=LOOPBACK, port=real_port)
    bridge.zmq_url = bridge.zmq_socket.getsockopt_string(zmq.LAST_ENDPOINT)
    bridge.web_url = f"http://{_url_host(host)}:{real_port}/static/"
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def stop(*_):
        os._exit(0)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)

    def watch_parent():  # the parent holds our stdin: its end (exit, crash, kill) ends us
        try:
            sys.stdin.buffer.read()
        finally:
            os._exit(0)

    threading.Thread(target=watch_parent, daemon=True).start()
    bridge.run()
    return 0


def check_port(host: str, port: int) -> None:
    """Refuse a busy port (or an address not of this machine) before any work is done.

    Raises:
        HandModelError: the port is in use or cannot be bound, or the host is unknown.
    """
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        raise HandModelError(f"--host {host!r} is not an address of this machine") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
        try:
            probe.bind(address)
        except OSError as exc:
            why = "is in use" if exc.errno == errno.EADDRINUSE else "cannot be used"
            raise HandModelError(f"viewer: port {port} on {host} {why}") from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m handmodel.apps.meshcat_server --host H --port P``."""
    parser = argparse.ArgumentParser(prog="python -m handmodel.apps.meshcat_server")
    parser.add_argument("--host", default=LOOPBACK)
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--index", default=None)
    args = parser.parse_args(argv)
    return _run(args.host, args.port, args.index)


def start(
    host: str = LOOPBACK, port: int = 0, index_html: str | None = None
) -> tuple[subprocess.Popen, str, str]:
    """Start the server as a child process.

    Args:
        host: the address the page is served on.
        port: its TCP port; 0 for any free port.
        index_html: the page to serve at ``/static/`` (default: meshcat's own).

    Returns:
        The process, the ZeroMQ URL and the web URL.

    Raises:
        HandModelError: the port is busy or the host cannot be bound.
        DependencyError: meshcat is not installed.
    """
    try:
        import meshcat  # noqa: F401
    except ImportError:
        raise DependencyError("meshcat", "the viewer") from None
    index_args: list[str] = []
    tmp = None
    if index_html is not None:  # handed over in a file the server reads once at its start
        import tempfile

        fd, tmp = tempfile.mkstemp(prefix="handmodel-viewer-", suffix=".html")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(index_html)
        index_args = ["--index", tmp]
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "handmodel.apps.meshcat_server", "--host", host,
         "--port", str(port), *index_args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # a Ctrl-C in the terminal reaches the parent, which stops us
    )  # fmt: skip
    found: dict[str, str] = {}
    timer = threading.Timer(_START_TIMEOUT_S, proc.kill)
    timer.start()
    try:
        while "web_url" not in found:
            line = proc.stdout.readline().decode("utf-8", "replace").strip()
            if not line:
                break
            key, _, value = line.partition("=")
            found[key] = value
            if key == "error":
                break
    except BaseException:
        stop(proc)
        raise
    finally:
        timer.cancel()
        if tmp is not None:
            os.unlink(tmp)
    if "web_url" not in found or "zmq_url" not in found:
        stop(proc)
        why = found.get("error", "the meshcat server did not start")
        raise HandModelError(f"viewer: {why}")
    return proc, found["zmq_url"], found["web_url"]


def stop(proc: subprocess.Popen) -> None:
    """Stop a server started by :func:`start` and reap it."""
    for stream in (proc.stdin,):
        if stream is not None and not stream.closed:
            try:
                stream.close()
            except OSError:
                pass
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    if proc.stdout is not None:
        proc.stdout.close()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
