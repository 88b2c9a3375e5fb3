"""The view's front door: a loopback TCP shim that lets a client offering only the older
WebSocket subprotocol name, `foxglove.websocket.v1`, reach the SDK's server, which accepts only
`foxglove.sdk.v1`.

Why a shim: the two names carry the same protocol (Foxglove's stance, foxglove/discussions
#1131; Lichtblick PR #819 just adds the new name beside the old), but foxglove-sdk 0.30.3, the
newest release, answers any other name with HTTP 400 ("Missing expected sec-websocket-protocol
header"): `rust/foxglove/src/websocket/handshake.rs` compares each offered value with one
constant and the Python binding exposes no option. Lichtblick before December 2025,
@foxglove/ws-protocol clients and older bridges' tools offer only the older name.

What it does, per connection: reads the HTTP upgrade request, adds `foxglove.sdk.v1` when the
client offered only an alias, forwards the request to the SDK server (listening on an
ephemeral loopback port), names the alias back in the 101 response (RFC 6455 4.1: a client
fails the connection if the server selects a name it did not offer), then copies bytes both
ways untouched. Sec-WebSocket-Accept depends only on the key, and WebSocket frames do not
depend on the subprotocol, so nothing past the headers needs rewriting. A client offering the
SDK's name passes through unchanged.
"""
from __future__ import annotations

import asyncio
import socket
import threading

SDK_NAME = "foxglove.sdk.v1"
ALIASES = ("foxglove.websocket.v1",)   # the same protocol under its name before the SDK
HEADER = b"sec-websocket-protocol"
MAX_HEAD = 64 * 1024                   # an upgrade request is a few hundred bytes
PIPE_CHUNK = 64 * 1024
SOCKET_BUFFER = 64 * 1024              # see _serve: bounds what the door holds for a slow client


def _split(head: bytes) -> list[bytes]:
    return head[:-4].split(b"\r\n") if head.endswith(b"\r\n\r\n") else head.split(b"\r\n")


def offered(head: bytes) -> list[str]:
    """The subprotocol names a request head offers, in order (every Sec-WebSocket-Protocol
    header, comma-separated values)."""
    names: list[str] = []
    for line in _split(head)[1:]:
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == HEADER:
            names += [v.strip() for v in value.decode("latin-1").split(",") if v.strip()]
    return names


def rewrite_request(head: bytes) -> tuple[bytes, str | None]:
    """The request head to forward, and the alias to name in the response (None: unchanged,
    the client offered the SDK's name or no known alias)."""
    names = offered(head)
    if SDK_NAME in names:
        return head, None
    alias = next((n for n in names if n in ALIASES), None)
    if alias is None:
        return head, None
    lines = _split(head)
    lines.insert(1, b"Sec-WebSocket-Protocol: " + SDK_NAME.encode())
    return b"\r\n".join(lines) + b"\r\n\r\n", alias


def rewrite_response(head: bytes, alias: str | None) -> bytes:
    """The response head to send back: the SDK's selected name replaced by the client's alias."""
    if alias is None:
        return head
    out = []
    for line in _split(head):
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == HEADER and value.strip() == SDK_NAME.encode():
            line = key + b": " + alias.encode()
        out.append(line)
    return b"\r\n".join(out) + b"\r\n\r\n"


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(PIPE_CHUNK):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass


def _bound(writer: asyncio.StreamWriter, option: int) -> None:
    sock = writer.get_extra_info("socket")
    if sock is not None:
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, SOCKET_BUFFER)
        except OSError:
            pass


def _close(writer: asyncio.StreamWriter) -> None:
    try:
        writer.close()
    except (ConnectionError, OSError, RuntimeError):
        pass


class FrontDoor:
    """Listens on (host, port) now (so a port in use is an error at construction) and pipes
    every connection to the SDK server on 127.0.0.1:upstream_port from a thread of its own."""

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.sock = socket.create_server((host, port), reuse_port=False)   # OSError if in use
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.loop = asyncio.new_event_loop()
        self._tasks: set[asyncio.Task] = set()
        self._writers: set[asyncio.StreamWriter] = set()
        self._ready = threading.Event()
        self.thread = threading.Thread(target=self._run, name="view-frontdoor", daemon=True)
        self.thread.start()
        self._ready.wait(5)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.server = self.loop.run_until_complete(asyncio.start_server(self._serve, sock=self.sock))
        self._ready.set()
        self.loop.run_forever()

    async def _serve(self, c_reader: asyncio.StreamReader, c_writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        self.connections += 1
        u_writer = None
        self._writers.add(c_writer)
        try:
            try:
                head = await c_reader.readuntil(b"\r\n\r\n")
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
                return                      # dropped before a whole request: nothing to forward
            head, alias = rewrite_request(head)
            try:
                u_reader, u_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port,
                                                                   limit=MAX_HEAD)
                u_writer.write(head)
                await u_writer.drain()
                resp = await u_reader.readuntil(b"\r\n\r\n")
                c_writer.write(rewrite_response(resp, alias))
                await c_writer.drain()
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
                return
            # Small fixed buffers on the door's two sockets: a slow client's backlog then stays
            # in the SDK's own per-client queue (its policy for slow clients) instead of piling
            # up, ever staler, in the door's kernel buffers (which loopback autotunes to MBs).
            _bound(u_writer, socket.SO_RCVBUF)
            _bound(c_writer, socket.SO_SNDBUF)
            # Either side closing ends both: a WebSocket has no use for a half-open connection.
            self._writers.add(u_writer)
            ups = asyncio.ensure_future(_pipe(u_reader, c_writer))
            downs = asyncio.ensure_future(_pipe(c_reader, u_writer))
            try:
                await asyncio.wait({ups, downs}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in (ups, downs):
                    t.cancel()
        except asyncio.CancelledError:
            pass        # stopping; asyncio's stream callback must not see a cancelled task
        finally:
            for w in (c_writer, u_writer):
                if w is not None:
                    _close(w)
                    self._writers.discard(w)
            self._tasks.discard(task)

    async def _shutdown(self) -> None:
        """No new connections; every open one dropped (its pipes then end by themselves)."""
        self.server.close()
        for w in list(self._writers):
            w.transport.abort()
        if self._tasks:
            await asyncio.wait(set(self._tasks), timeout=5)

    def stop(self) -> None:
        if not self.thread.is_alive():
            return
        fut = asyncio.run_coroutine_threadsafe(self._shutdown(), self.loop)
        try:
            fut.result(timeout=5)
        except Exception:  # noqa: BLE001 - stopping: a connection that would not close is dropped
            pass
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5)
